"""Labelled recordings -> a :class:`~streamrec.model.Model` (codebooks, references, thresholds)."""
