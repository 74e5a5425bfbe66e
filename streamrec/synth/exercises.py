"""The exercise library (labelled motions) and the distractors (unlabelled movements).

Exercises are built from shared strokes, so the symbol level matters: the same primitive of
a body part appears in several exercises and only the sequence (and the other parts) tells
them apart. Shared strokes (see :func:`shared_strokes`):

* ``arm_side_up/down_l/_r``: ``arm_raise_side``, ``jumping_jack``, ``side_bend_*`` (one arm);
* ``arm_front_up/down_l/_r``: ``arm_raise_front``, ``overhead_clap``;
* ``punch_out/back_l/_r``: ``left_punch``/``right_punch`` and ``one_two_punch`` (both);
* ``knee_bend/straighten_l/_r``: ``squat`` (both legs) and ``lunge`` (front leg);
* ``knee_up/down_l/_r``: ``left_knee_lift``/``right_knee_lift`` and ``march`` (both).

Angles are degrees of the nominal performer at amplitude 1 (see :mod:`.body` for the DOFs).
"""

from __future__ import annotations

from streamrec.synth.motion import Beat, Exercise, Move, Stroke, moves, stroke

# --- a small vocabulary --------------------------------------------------------------------


def to(**values: float) -> tuple[Move, ...]:
    """Minimum-jerk moves to ``values``."""
    return moves("to", values)


def lead(**values: float) -> tuple[Move, ...]:
    return moves("lead", values)


def lag(**values: float) -> tuple[Move, ...]:
    return moves("lag", values)


def early(**values: float) -> tuple[Move, ...]:
    return moves("early", values)


def late(**values: float) -> tuple[Move, ...]:
    return moves("late", values)


def left(**values: float) -> dict[str, float]:
    """Left-side DOF names: ``left(elbow=90)`` is ``{"l_elbow": 90}``."""
    return {f"l_{k}": v for k, v in values.items()}


def both(**values: float) -> dict[str, float]:
    """The same values on both sides."""
    return {f"{s}_{k}": v for s in "lr" for k, v in values.items()}


def side(name: str, *groups: tuple[Move, ...]) -> tuple[Stroke, Stroke]:
    """A stroke written for the left side and its mirror: ``name_l``, ``name_r``."""
    s = stroke(f"{name}_l", *groups)
    return s, s.mirrored(f"{name}_r")


def beat(duration: float, *strokes: Stroke) -> Beat:
    return Beat(duration, strokes)


def hold(duration: float) -> Beat:
    return Beat(duration)


L, R = 0, 1

# --- poses ---------------------------------------------------------------------------------

ARM_HANG = {"sh_flex": 0.0, "sh_abd": 7.0, "sh_rot": 0.0, "elbow": 12.0}
GUARD = both(sh_flex=30.0, sh_abd=15.0, sh_rot=30.0, elbow=120.0)
HANDS_ON_HIPS = both(sh_flex=-15.0, sh_abd=40.0, sh_rot=50.0, elbow=95.0)
T_POSE = both(sh_abd=90.0, elbow=0.0)
ARMS_AT_CHEST = both(sh_flex=10.0, sh_abd=80.0, elbow=135.0)
MARCH_ARMS = both(elbow=60.0)

# --- strokes -------------------------------------------------------------------------------

ARM_SIDE_UP = side("arm_side_up", to(**left(sh_abd=165.0, elbow=5.0)))
ARM_SIDE_DOWN = side("arm_side_down", to(**left(sh_abd=7.0, elbow=12.0)))
ARM_FRONT_UP = side("arm_front_up", to(**left(sh_flex=165.0, sh_abd=0.0, elbow=5.0)))
ARM_FRONT_DOWN = side("arm_front_down", to(**left(**ARM_HANG)))
# Overhead (reached by flexion) a positive abduction brings the hands towards the midline.
CLAP_IN = side("clap_in", to(**left(sh_abd=14.0)))
CLAP_OUT = side("clap_out", to(**left(sh_abd=0.0)))
PUNCH_OUT = side(
    "punch_out", to(**left(sh_flex=85.0, sh_abd=-5.0, sh_rot=0.0, elbow=5.0), spine_twist=-12.0)
)
PUNCH_BACK = side(
    "punch_back", to(**left(sh_flex=30.0, sh_abd=15.0, sh_rot=30.0, elbow=120.0), spine_twist=0.0)
)
# The knee leads on the way down and follows on the way up, so a lunge's front foot leaves
# and meets the floor steeply instead of skimming it.
KNEE_BEND = side("knee_bend", to(l_hip_flex=75.0), lead(l_knee=95.0))
KNEE_STRAIGHTEN = side("knee_straighten", to(l_hip_flex=0.0), lag(l_knee=0.0))
# A knee lift moves the weight onto the other foot first and back after landing; the knee
# leads (lags) so the foot leaves (meets) the floor vertically; the toes point down only
# while the foot is in the air. ``support`` is the weight on the left foot.
KNEE_UP = side(
    "knee_up", to(l_hip_flex=90.0), lead(l_knee=90.0), late(l_ankle=-20.0), early(support=0.0)
)
KNEE_DOWN = side(
    "knee_down", to(l_hip_flex=0.0), lag(l_knee=0.0), early(l_ankle=0.0), late(support=0.5)
)
# A lunge's back leg: its knee is solved so both feet stand on the floor.
BACK_LEG = side(
    "back_leg",
    to(l_hip_flex=-25.0, l_ankle=-50.0),
    moves("level", {"l_knee": 80.0}),
    early(support=1.0),
)
BACK_LEG_RETURN = side(
    "back_leg_return", to(l_hip_flex=0.0, l_knee=0.0, l_ankle=0.0), late(support=0.5)
)
LEGS_OUT = stroke("legs_out", to(**both(hip_abd=12.0)))
LEGS_IN = stroke("legs_in", to(**both(hip_abd=0.0)))
JUMP = stroke("jump", moves("bump", {"lift": 0.07}))
ARM_FORWARD = side("arm_forward", to(**left(sh_flex=80.0, sh_abd=5.0, elbow=5.0)))
ARM_FORWARD_DOWN = side("arm_forward_down", to(**left(**ARM_HANG)))
TRUNK_LEAN = stroke("trunk_lean", to(spine_flex=35.0))
TRUNK_UPRIGHT = stroke("trunk_upright", to(spine_flex=0.0))
# Bending from the hips: the legs lean forward 15° so the hips go back over the heels.
BEND_FORWARD = stroke(
    "bend_forward", to(pelvis_flex=70.0, spine_flex=55.0, neck_flex=10.0, **both(hip_flex=15.0))
)
BEND_UP = stroke(
    "bend_up", to(pelvis_flex=0.0, spine_flex=0.0, neck_flex=0.0, **both(hip_flex=0.0))
)
ARM_REACH = side("arm_reach", to(**left(sh_flex=125.0, sh_abd=4.0, elbow=5.0)))
ARM_LOWER = side("arm_lower", to(**left(**ARM_HANG)))
SIDE_BEND = side("side_bend", to(spine_bend=35.0, **left(sh_abd=4.0, elbow=4.0)))
SIDE_RETURN = side("side_return", to(spine_bend=0.0, **left(sh_abd=7.0, elbow=12.0)))
TWIST = side("twist", to(spine_twist=45.0, neck_twist=12.0))
TWIST_CENTER = stroke("twist_center", to(spine_twist=0.0, neck_twist=0.0))
# One circle, starting from and ending at the T pose: flexion traces sin, abduction 1 − cos.
CIRCLE = side("circle", moves("sin", {"l_sh_flex": 20.0}), moves("vers", {"l_sh_abd": 30.0}))
# March arm swing when the left knee lifts: right arm forward, left arm back.
SWING = side("swing", to(r_sh_flex=40.0, r_elbow=85.0, l_sh_flex=-30.0, l_elbow=40.0))
SWING_CENTER = stroke("swing_center", to(**both(sh_flex=0.0, elbow=60.0)))


def _library() -> list[Exercise]:
    up, down, fup, fdown = ARM_SIDE_UP, ARM_SIDE_DOWN, ARM_FRONT_UP, ARM_FRONT_DOWN
    out, back, kup, kdown = PUNCH_OUT, PUNCH_BACK, KNEE_UP, KNEE_DOWN
    bend, straight = KNEE_BEND, KNEE_STRAIGHTEN
    # fmt: off
    return [
        Exercise("jumping_jack", (
            beat(0.5, up[L], up[R], LEGS_OUT, JUMP),
            beat(0.5, down[L], down[R], LEGS_IN, JUMP),
        ), description="jump the feet apart while raising both arms sideways overhead, and back"),
        Exercise("arm_raise_side", (
            beat(0.9, up[L], up[R]), hold(0.3), beat(0.9, down[L], down[R]),
        ), description="raise both straight arms sideways overhead and lower them"),
        Exercise("arm_raise_front", (
            beat(0.9, fup[L], fup[R]), hold(0.3), beat(0.9, fdown[L], fdown[R]),
        ), description="raise both straight arms forward overhead and lower them"),
        Exercise("overhead_clap", (
            beat(0.8, fup[L], fup[R]),
            beat(0.2, CLAP_IN[L], CLAP_IN[R]), beat(0.2, CLAP_OUT[L], CLAP_OUT[R]),
            beat(0.2, CLAP_IN[L], CLAP_IN[R]), beat(0.2, CLAP_OUT[L], CLAP_OUT[R]),
            beat(0.8, fdown[L], fdown[R]),
        ), description="raise the arms forward overhead, clap twice, lower them"),
        Exercise("left_punch", (
            beat(0.4, out[L]), beat(0.5, back[L]),
        ), start=GUARD, description="from a boxing guard, punch straight forward with the left"),
        Exercise("right_punch", (
            beat(0.4, out[R]), beat(0.5, back[R]),
        ), start=GUARD, description="from a boxing guard, punch straight forward with the right"),
        Exercise("one_two_punch", (
            beat(0.35, out[L]), beat(0.45, back[L]), beat(0.35, out[R]), beat(0.45, back[R]),
        ), start=GUARD, description="from a boxing guard, left punch then right punch"),
        Exercise("squat", (
            beat(1.0, bend[L], bend[R], TRUNK_LEAN, ARM_FORWARD[L], ARM_FORWARD[R]),
            hold(0.25),
            beat(1.0, straight[L], straight[R], TRUNK_UPRIGHT,
                 ARM_FORWARD_DOWN[L], ARM_FORWARD_DOWN[R]),
        ), description="squat to thighs parallel, arms forward for balance, and stand up"),
        Exercise("lunge", (
            beat(0.9, bend[R], BACK_LEG[L]), hold(0.25), beat(0.9, straight[R], BACK_LEG_RETURN[L]),
        ), start=HANDS_ON_HIPS, description="hands on hips, lunge forward on the right leg"),
        Exercise("left_knee_lift", (
            beat(0.6, kup[L]), hold(0.15), beat(0.6, kdown[L]),
        ), start=HANDS_ON_HIPS, description="hands on hips, lift the left knee to hip height"),
        Exercise("right_knee_lift", (
            beat(0.6, kup[R]), hold(0.15), beat(0.6, kdown[R]),
        ), start=HANDS_ON_HIPS, description="hands on hips, lift the right knee to hip height"),
        Exercise("march", (
            beat(0.5, kup[L], SWING[L]), beat(0.5, kdown[L], SWING_CENTER),
            beat(0.5, kup[R], SWING[R]), beat(0.5, kdown[R], SWING_CENTER),
        ), start=MARCH_ARMS, description="high-knee march on the spot, left then right"),
        Exercise("toe_touch", (
            beat(1.0, BEND_FORWARD, ARM_REACH[L], ARM_REACH[R]),
            hold(0.25),
            beat(1.0, BEND_UP, ARM_LOWER[L], ARM_LOWER[R]),
        ), description="bend forward from the hips and reach for the toes"),
        Exercise("side_bend_left", (
            beat(0.5, up[R]), beat(0.7, SIDE_BEND[L]), hold(0.1), beat(0.7, SIDE_RETURN[L]),
            beat(0.5, down[R]),
        ), description="raise the right arm overhead, bend the trunk to the left, return"),
        Exercise("side_bend_right", (
            beat(0.5, up[L]), beat(0.7, SIDE_BEND[R]), hold(0.1), beat(0.7, SIDE_RETURN[R]),
            beat(0.5, down[L]),
        ), description="raise the left arm overhead, bend the trunk to the right, return"),
        Exercise("arm_circle", (
            beat(1.1, CIRCLE[L], CIRCLE[R]),
        ), start=T_POSE, description="arms out sideways, one circle of both arms"),
        Exercise("torso_twist", (
            beat(0.6, TWIST[L]), hold(0.1), beat(0.8, TWIST[R]), hold(0.1),
            beat(0.6, TWIST_CENTER),
        ), start=ARMS_AT_CHEST, description="forearms at chest height, twist left, right, centre"),
    ]
    # fmt: on


#: The labelled exercises, by name.
EXERCISES: dict[str, Exercise] = {e.name: e for e in _library()}


# --- distractors ---------------------------------------------------------------------------


def _distractors() -> list[Exercise]:
    hand_to_head = stroke("hand_to_head_r", to(r_sh_flex=140.0, r_sh_abd=45.0, r_elbow=130.0))
    hand_down = stroke(
        "hand_down_r", to(r_sh_flex=0.0, r_sh_abd=7.0, r_elbow=12.0, r_wrist=0.0, r_sh_rot=0.0)
    )
    scratch = stroke("scratch_r", moves("osc", {"r_wrist": 12.0, "r_elbow": 4.0}, cycles=3))
    hand_to_brow = stroke(
        "hand_to_brow_r", to(r_sh_flex=85.0, r_sh_abd=35.0, r_sh_rot=0.0, r_elbow=128.0)
    )
    wipe = stroke("wipe_across_r", to(r_sh_flex=98.0, r_sh_abd=23.0, r_sh_rot=26.0, r_elbow=111.0))
    to_waist = stroke(
        "hands_to_waist", to(**both(sh_flex=-5.0, sh_abd=15.0, sh_rot=60.0, elbow=80.0))
    )
    tug = stroke("tug", moves("bump", both(sh_flex=-10.0, elbow=-15.0)))
    release = stroke("hands_release", to(**both(**ARM_HANG)))
    shake = stroke(
        "shake_arms",
        moves("osc", {**both(elbow=25.0, sh_abd=6.0), "l_wrist": 30.0, "r_wrist": -30.0}, 5),
    )
    watch_up = stroke(
        "watch_up", to(neck_flex=30.0, **left(sh_flex=40.0, sh_abd=20.0, sh_rot=60.0, elbow=105.0))
    )
    watch_down = stroke("watch_down", to(neck_flex=0.0, **left(**ARM_HANG)))
    stretch_up = stroke(
        "stretch_up",
        to(spine_flex=-12.0, neck_flex=-15.0, **both(sh_flex=175.0, sh_abd=20.0, elbow=20.0)),
    )
    stretch_down = stroke("stretch_down", to(spine_flex=0.0, neck_flex=0.0, **both(**ARM_HANG)))
    shift = stroke(
        "shift_left", to(l_hip_abd=-6.0, r_hip_abd=6.0, spine_bend=-3.0), early(support=1.0)
    )
    unshift = stroke(
        "shift_back", to(l_hip_abd=0.0, r_hip_abd=0.0, spine_bend=0.0), late(support=0.5)
    )
    look_left = stroke("look_left", to(neck_twist=60.0, spine_twist=10.0))
    look_right = stroke("look_right", to(neck_twist=-50.0, spine_twist=-5.0))
    look_ahead = stroke("look_ahead", to(neck_twist=0.0, spine_twist=0.0))
    # fmt: off
    return [
        Exercise("scratch_head", (
            beat(0.8, hand_to_head), beat(0.7, scratch), beat(0.8, hand_down),
        ), description="scratch the head with the right hand"),
        Exercise("wipe_brow", (
            beat(0.8, hand_to_brow), beat(0.5, wipe), beat(0.8, hand_down),
        ), description="wipe the forehead with the right hand"),
        Exercise("adjust_clothes", (
            beat(0.6, to_waist), beat(0.5, tug), hold(0.3), beat(0.6, release),
        ), description="tug the shirt down at the waist"),
        Exercise("shake_arms", (
            beat(1.4, shake),
        ), description="shake the arms loose"),
        Exercise("check_watch", (
            beat(0.7, watch_up), hold(1.0), beat(0.7, watch_down),
        ), description="look at a watch on the left wrist"),
        Exercise("stretch", (
            beat(1.5, stretch_up), hold(1.0), beat(1.5, stretch_down),
        ), description="slow overhead stretch, leaning back a little"),
        Exercise("shift_weight", (
            beat(0.9, shift), hold(0.8), beat(0.9, unshift),
        ), description="shift the weight onto the left leg and back"),
        Exercise("look_around", (
            beat(0.7, look_left), hold(0.5), beat(1.0, look_right), hold(0.4),
            beat(0.7, look_ahead),
        ), description="look over the left shoulder, then the right"),
    ]
    # fmt: on


#: Unlabelled movements that are not exercises (the recognizer must stay silent on them).
DISTRACTORS: dict[str, Exercise] = {e.name: e for e in _distractors()}


def shared_strokes() -> dict[str, tuple[str, ...]]:
    """Strokes used by more than one exercise: stroke name -> exercises using it."""
    users: dict[str, list[str]] = {}
    for e in EXERCISES.values():
        for s in dict.fromkeys(e.strokes):
            users.setdefault(s, []).append(e.name)
    return {s: tuple(names) for s, names in users.items() if len(names) > 1}
