"""Numba kernels: arrays and scalars in, preallocated state updated in place.

Kernels import numpy and numba only. Their flags live in :mod:`streamrec.kernels.config`.
"""
