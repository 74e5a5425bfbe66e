"""Whole-body spotting: one CDP over body states (pose vectors or symbols) with its
decision rules."""
