"""Spotting methods: whole-body CDP (``body``: pose or symbol states) and the paper's
per-part spotters with fusion (``parts``)."""
