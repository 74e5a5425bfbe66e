"""Scoring a model on labelled recordings: the paper's measures, event scores, reports and plots."""
