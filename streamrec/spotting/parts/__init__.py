"""The paper's per-part spotting: one CDP spotter per part and motion, then fusion into
whole-body events."""
