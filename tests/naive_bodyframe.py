"""Plain numpy reference for ``streamrec/kernels/bodyframe.py``, frame by frame."""

from __future__ import annotations

import math

import numpy as np


def naive_body_frame(positions, times, markers, parts, opts, fps):
    idx = {m: i for i, m in enumerate(markers)}
    up = np.eye(3)["xyz".index(opts.up)]
    size_frames = max(1, round(opts.size_s * fps))
    sizes: list[float] = []
    lat = None
    last_t = None
    out = np.full((len(times), len(parts), 3), np.nan)
    for i, t in enumerate(times):
        x = positions[i]
        if opts.size is not None and len(sizes) < size_frames:
            d = float(np.linalg.norm(x[idx[opts.size[0]]] - x[idx[opts.size[1]]]))
            if math.isfinite(d) and d > 0:
                sizes.append(d)
        if opts.size is None:
            scale = 1.0
        else:
            scale = opts.nominal_size_m / float(np.mean(sizes)) if sizes else math.nan
        if opts.left is not None:
            v = x[idx[opts.right]] - x[idx[opts.left]]
            v = v - np.dot(v, up) * up
            n = float(np.linalg.norm(v))
            if math.isfinite(n) and n > 1e-9:
                v = v / n
                if lat is None:
                    lat = v
                else:
                    a = 1.0
                    if opts.heading_tau_s > 0 and last_t is not None:
                        a = 1.0 - math.exp(-(t - last_t) / opts.heading_tau_s)
                    lat = lat + a * (v - lat)
            last_t = t
            axis_x = lat / np.linalg.norm(lat) if lat is not None else np.full(3, np.nan)
        else:
            axis_x = np.eye(3)[("xyz".index(opts.up) + 1) % 3]
        axis_y = np.cross(up, axis_x)
        origin = x[idx[opts.root]] if opts.root is not None else np.zeros(3)
        for k, p in enumerate(parts):
            d = x[idx[p]] - origin
            out[i, k] = np.array([d @ axis_x, d @ axis_y, d @ up]) * scale
    return out
