"""Synthetic motion-capture sessions of aerobic exercises, with honest labels.

The project's own test and demo data: a 24-marker skeleton driven by exercise keyframes
(minimum-jerk timing, forward kinematics so bones keep their lengths), performers that
differ in size, tempo and range of motion, rests with postural sway, unlabelled distractor
movements, and the effects of optical capture (jitter, tremor, occlusion gaps, dropped
frames). Labels come from what was generated, never from the signal.
"""

from __future__ import annotations

from streamrec.synth.body import (
    DOFS,
    MARKERS,
    NOMINAL_BONES,
    RIGID_PAIRS,
    Performer,
    sample_performer,
)
from streamrec.synth.exercises import DISTRACTORS, EXERCISES, shared_strokes
from streamrec.synth.motion import Beat, Exercise, Move, Span, Stroke
from streamrec.synth.noise import NoiseOptions
from streamrec.synth.session import (
    SynthSession,
    Take,
    render_exercise,
    session_seed,
    synthesize_session,
    synthesize_session_full,
    write_sessions,
)

__all__ = [
    "DISTRACTORS",
    "DOFS",
    "EXERCISES",
    "MARKERS",
    "NOMINAL_BONES",
    "RIGID_PAIRS",
    "Beat",
    "Exercise",
    "Move",
    "NoiseOptions",
    "Performer",
    "Span",
    "Stroke",
    "SynthSession",
    "Take",
    "render_exercise",
    "sample_performer",
    "session_seed",
    "shared_strokes",
    "synthesize_session",
    "synthesize_session_full",
    "write_sessions",
]
