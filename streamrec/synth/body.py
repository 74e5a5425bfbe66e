"""The synthetic performer: a 24-marker kinematic skeleton and its forward kinematics.

World frame: metres, ``z`` up, the performer faces ``+y`` (so their right hand is ``+x``).
A pose is a vector of degrees of freedom (:data:`DOFS`): joint angles in **degrees** plus two
bookkeeping values, ``lift`` (metres the whole body is raised, i.e. a jump) and ``support``
(the weight carried by the left foot, 0..1: the foot that must not slide).

Angles are semantic and mirror-symmetric: ``sh_flex`` raises an arm forward, ``sh_abd`` out to
the side, ``sh_rot`` is internal rotation, ``elbow``/``knee`` flex the joint, ``hip_flex`` is the
thigh's angle forward of vertical, ``ankle`` tilts the foot toes-up relative to flat on the floor
(the flat-foot angle is worked out from the leg), ``spine_bend``/``spine_twist``/``neck_twist``
are positive to the performer's left.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from streamrec.errors import ConfigError
from streamrec.rotations import axis_rotations as _rot

#: The 24 markers (the paper's count), in column order.
MARKERS: tuple[str, ...] = (
    "head_top",
    "head",
    "neck",
    "chest",
    "spine",
    "pelvis",
    "l_shoulder",
    "l_elbow",
    "l_wrist",
    "l_hand",
    "r_shoulder",
    "r_elbow",
    "r_wrist",
    "r_hand",
    "l_hip",
    "l_knee",
    "l_ankle",
    "l_heel",
    "l_toe",
    "r_hip",
    "r_knee",
    "r_ankle",
    "r_heel",
    "r_toe",
)
MARKER_INDEX: dict[str, int] = {m: i for i, m in enumerate(MARKERS)}

_SIDE_DOFS = (
    "sh_flex",
    "sh_abd",
    "sh_rot",
    "elbow",
    "wrist",
    "hip_flex",
    "hip_abd",
    "knee",
    "ankle",
)
#: Degrees of freedom of a pose, in column order.
DOFS: tuple[str, ...] = (
    "lift",
    "support",
    "pelvis_flex",
    "spine_flex",
    "spine_bend",
    "spine_twist",
    "neck_flex",
    "neck_twist",
    *(f"l_{d}" for d in _SIDE_DOFS),
    *(f"r_{d}" for d in _SIDE_DOFS),
)
DOF_INDEX: dict[str, int] = {d: i for i, d in enumerate(DOFS)}

#: DOFs whose sign flips when a movement is mirrored left <-> right.
LATERAL_DOFS = frozenset({"spine_bend", "spine_twist", "neck_twist"})
#: DOFs that are not joint angles: never scaled by the performer's amplitude.
BOOKKEEPING_DOFS = frozenset({"support"})

#: Standing pose: arms hanging slightly away from the body, elbows a little bent.
NEUTRAL: dict[str, float] = {
    "support": 0.5,
    "l_sh_abd": 7.0,
    "r_sh_abd": 7.0,
    "l_elbow": 12.0,
    "r_elbow": 12.0,
}

_LIMITS_BASE: dict[str, tuple[float, float]] = {
    "lift": (0.0, 0.4),
    "support": (0.0, 1.0),
    "pelvis_flex": (-20.0, 80.0),
    "spine_flex": (-35.0, 90.0),
    "spine_bend": (-45.0, 45.0),
    "spine_twist": (-60.0, 60.0),
    "neck_flex": (-45.0, 60.0),
    "neck_twist": (-80.0, 80.0),
    "sh_flex": (-60.0, 180.0),
    "sh_abd": (-30.0, 180.0),
    "sh_rot": (-80.0, 90.0),
    "elbow": (0.0, 150.0),
    "wrist": (-70.0, 70.0),
    "hip_flex": (-30.0, 125.0),
    "hip_abd": (-20.0, 45.0),
    "knee": (0.0, 140.0),
    "ankle": (-70.0, 35.0),
}
#: Range of motion of every DOF (degrees; metres for ``lift``).
LIMITS: dict[str, tuple[float, float]] = {
    d: _LIMITS_BASE[d[2:] if d[:2] in ("l_", "r_") else d] for d in DOFS
}

#: Bone lengths of the nominal (1.72 m) performer, metres.
NOMINAL_BONES: dict[str, float] = {
    "lumbar": 0.16,  # pelvis -> spine (lower back)
    "thorax": 0.30,  # spine -> neck (C7)
    "head": 0.13,  # neck -> head marker
    "head_top": 0.10,  # head marker -> top of the head
    "shoulder": 0.18,  # neck -> shoulder, across
    "upper_arm": 0.29,
    "forearm": 0.26,
    "hand": 0.08,  # wrist -> knuckles
    "hip": 0.09,  # pelvis -> hip joint, across
    "pelvis_drop": 0.08,  # pelvis marker above the hip joints
    "thigh": 0.44,
    "shank": 0.43,
    "ankle": 0.065,  # ankle joint above the heel/toe markers
    "foot": 0.16,  # ankle -> toe marker, forward
    "heel": 0.05,  # ankle -> heel marker, backward
}
#: Bones that scale together: one proportion factor per group.
BONE_GROUPS: dict[str, tuple[str, ...]] = {
    "torso": ("lumbar", "thorax"),
    "head": ("head", "head_top"),
    "shoulders": ("shoulder",),
    "upper_arm": ("upper_arm",),
    "forearm": ("forearm", "hand"),
    "hips": ("hip", "pelvis_drop"),
    "thigh": ("thigh",),
    "shank": ("shank", "ankle"),
    "foot": ("foot", "heel"),
}
#: Height of the heel and toe markers above the floor when the foot is flat (marker radius).
MARKER_FLOOR = 0.015
#: Largest relative deviation of any bone from its nominal length.
BONE_TOLERANCE = 0.15

#: Pairs of markers joined by one rigid bone (their distance never changes).
RIGID_PAIRS: tuple[tuple[str, str], ...] = (
    ("l_shoulder", "l_elbow"),
    ("l_elbow", "l_wrist"),
    ("l_wrist", "l_hand"),
    ("r_shoulder", "r_elbow"),
    ("r_elbow", "r_wrist"),
    ("r_wrist", "r_hand"),
    ("l_hip", "l_knee"),
    ("l_knee", "l_ankle"),
    ("l_ankle", "l_heel"),
    ("l_ankle", "l_toe"),
    ("r_hip", "r_knee"),
    ("r_knee", "r_ankle"),
    ("r_ankle", "r_heel"),
    ("r_ankle", "r_toe"),
    ("l_hip", "r_hip"),
    ("pelvis", "l_hip"),
    ("head", "head_top"),
    ("neck", "head"),
    ("neck", "l_shoulder"),
    ("neck", "r_shoulder"),
)


@dataclass(frozen=True)
class Performer:
    """One person: bone lengths, tempo, range of motion and where they stand.

    ``tempo`` multiplies movement speed (1.3 = 30 % faster); ``amplitude`` scales joint-angle
    excursions from the neutral pose; ``offset`` (metres) and ``heading`` (radians,
    counter-clockwise from facing ``+y``) place them in the room; ``sway`` scales the
    postural sway; the two jitters are the relative spread of tempo and amplitude from one
    repetition to the next.
    """

    bones: Mapping[str, float] = field(default_factory=lambda: dict(NOMINAL_BONES))
    tempo: float = 1.0
    amplitude: float = 1.0
    offset: tuple[float, float] = (0.0, 0.0)
    heading: float = 0.0
    sway: float = 1.0
    tempo_jitter: float = 0.05
    amplitude_jitter: float = 0.04

    def __post_init__(self) -> None:
        missing = sorted(set(NOMINAL_BONES) - set(self.bones))
        if missing:
            raise ConfigError(f"Performer.bones lacks {missing}")
        if not all(v > 0 for v in self.bones.values()):
            raise ConfigError(f"Performer.bones must all be positive: {dict(self.bones)}")
        for name in ("tempo", "amplitude"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ConfigError(f"Performer.{name} must be positive, got {value}")

    def bone(self, name: str) -> float:
        """Length of bone ``name`` in metres."""
        return float(self.bones[name])

    @property
    def height(self) -> float:
        """Standing height to the head-top marker, metres."""
        b = self.bones
        return float(
            MARKER_FLOOR
            + b["ankle"]
            + b["shank"]
            + b["thigh"]
            + b["pelvis_drop"]
            + b["lumbar"]
            + b["thorax"]
            + b["head"]
            + b["head_top"]
        )


def sample_performer(rng: np.random.Generator) -> Performer:
    """A random performer: overall size ±10 %, proportions ±5 % per group (each bone within
    ±15 % of nominal), tempo ±30 %, amplitude ±20 %, up to 0.6 m and 20° from the room centre."""
    size = rng.uniform(0.90, 1.10)
    bones: dict[str, float] = {}
    for bone_names in BONE_GROUPS.values():
        factor = float(np.clip(size * rng.uniform(0.95, 1.05), 0.86, 1.14))
        for b in bone_names:
            bones[b] = NOMINAL_BONES[b] * factor
    return Performer(
        bones=bones,
        tempo=float(rng.uniform(0.7, 1.3)),
        amplitude=float(rng.uniform(0.8, 1.2)),
        offset=(float(rng.uniform(-0.6, 0.6)), float(rng.uniform(-0.6, 0.6))),
        heading=float(np.deg2rad(rng.uniform(-20.0, 20.0))),
        sway=float(rng.uniform(0.6, 1.4)),
        tempo_jitter=float(rng.uniform(0.03, 0.07)),
        amplitude_jitter=float(rng.uniform(0.02, 0.05)),
    )


def neutral_vector() -> np.ndarray:
    """The neutral pose as a DOF vector."""
    q = np.zeros(len(DOFS))
    for name, value in NEUTRAL.items():
        q[DOF_INDEX[name]] = value
    return q


# --- rotations, vectorised over frames ---------------------------------------------------


def _apply(r: np.ndarray, v: np.ndarray | tuple[float, float, float]) -> np.ndarray:
    """Rotate the fixed vector ``v`` by every frame's rotation: ``(T, 3)``."""
    return r @ np.asarray(v, dtype=np.float64)


def skeleton(q: np.ndarray, bones: Mapping[str, float]) -> np.ndarray:
    """Marker positions ``(T, 24, 3)`` relative to the pelvis marker, before foot placement."""
    n = q.shape[0]

    def dof(name: str) -> np.ndarray:
        return q[:, DOF_INDEX[name]]

    b = bones
    out = np.zeros((n, len(MARKERS), 3))

    def put(name: str, p: np.ndarray) -> None:
        out[:, MARKER_INDEX[name]] = p

    pf = dof("pelvis_flex")
    r_pel = _rot(0, -pf)
    half = (_rot(2, dof("spine_twist") / 2) @ _rot(1, -dof("spine_bend") / 2)) @ _rot(
        0, -dof("spine_flex") / 2
    )
    r_lum = r_pel @ half
    p_spine = _apply(r_lum, (0.0, 0.0, b["lumbar"]))
    r_tho = r_lum @ half
    p_neck = p_spine + _apply(r_tho, (0.0, 0.0, b["thorax"]))
    r_neck = r_tho @ _rot(2, dof("neck_twist")) @ _rot(0, -dof("neck_flex"))
    put("pelvis", np.zeros((n, 3)))
    put("spine", p_spine + _apply(r_lum, (0.0, -0.08, 0.0)))
    put("chest", p_spine + _apply(r_tho, (0.0, 0.10, 0.55 * b["thorax"])))
    put("neck", p_neck)
    put("head", p_neck + _apply(r_neck, (0.0, 0.09, b["head"])))  # on the forehead
    put("head_top", p_neck + _apply(r_neck, (0.0, 0.01, b["head"] + b["head_top"])))

    for side, sx in (("l", -1.0), ("r", 1.0)):
        # Arm. Left abduction is +y rotation (moves a hanging arm to -x); right is mirrored.
        p_sh = p_neck + _apply(r_tho, (sx * b["shoulder"], 0.0, -0.04))
        r_sh = (
            r_tho
            @ _rot(1, -sx * dof(f"{side}_sh_abd"))
            @ _rot(0, dof(f"{side}_sh_flex"))
            @ _rot(2, sx * dof(f"{side}_sh_rot"))
        )
        p_el = p_sh + _apply(r_sh, (0.0, 0.0, -b["upper_arm"]))
        r_el = r_sh @ _rot(0, dof(f"{side}_elbow"))
        p_wr = p_el + _apply(r_el, (0.0, 0.0, -b["forearm"]))
        r_wr = r_el @ _rot(0, dof(f"{side}_wrist"))
        put(f"{side}_shoulder", p_sh)
        put(f"{side}_elbow", p_el)
        put(f"{side}_wrist", p_wr)
        put(f"{side}_hand", p_wr + _apply(r_wr, (0.0, 0.0, -b["hand"])))
        # Leg. hip_flex is the thigh's angle from vertical, so the pelvis tilt is undone here.
        hip_flex = dof(f"{side}_hip_flex")
        knee = dof(f"{side}_knee")
        p_hip = _apply(r_pel, (sx * b["hip"], 0.0, -b["pelvis_drop"]))
        r_hip = r_pel @ _rot(1, -sx * dof(f"{side}_hip_abd")) @ _rot(0, hip_flex + pf)
        p_kn = p_hip + _apply(r_hip, (0.0, 0.0, -b["thigh"]))
        r_kn = r_hip @ _rot(0, -knee)
        p_an = p_kn + _apply(r_kn, (0.0, 0.0, -b["shank"]))
        r_an = r_kn @ _rot(0, knee - hip_flex + dof(f"{side}_ankle"))
        put(f"{side}_hip", p_hip)
        put(f"{side}_knee", p_kn)
        put(f"{side}_ankle", p_an)
        put(f"{side}_heel", p_an + _apply(r_an, (0.0, -b["heel"], -b["ankle"])))
        put(f"{side}_toe", p_an + _apply(r_an, (0.0, b["foot"], -b["ankle"])))
    return out


_FOOT_MARKERS = [MARKER_INDEX[m] for m in ("l_heel", "l_toe", "r_heel", "r_toe")]


def forward_kinematics(
    q: np.ndarray, performer: Performer, tilt: np.ndarray | None = None
) -> np.ndarray:
    """Marker positions ``(T, 24, 3)`` of the poses ``q`` ``(T, len(DOFS))``, feet on the floor.

    ``tilt`` ``(T, 2)`` (degrees about x and y) leans the whole body, the ankle strategy of
    postural sway. Then the lowest foot marker is put on the floor (plus ``lift``), and the
    supporting foot (the ``support``-weighted mix of the two feet's floor contacts: mid-foot
    when flat, the toes when the heel is up) where it stands in the neutral pose, so feet
    neither sink nor slide. The performer stands near the origin facing ``+y``.
    """
    q = np.asarray(q, dtype=np.float64)
    pos = skeleton(q, performer.bones)
    if tilt is not None:
        lean = _rot(1, tilt[:, 1]) @ _rot(0, tilt[:, 0])
        pos = np.einsum("tij,tmj->tmi", lean, pos)
    rest = skeleton(neutral_vector()[None, :], performer.bones)[0]
    w = np.clip(q[:, DOF_INDEX["support"]], 0.0, 1.0)[:, None]
    feet = []
    for side in "lr":
        heel, toe = MARKER_INDEX[f"{side}_heel"], MARKER_INDEX[f"{side}_toe"]
        # The foot's floor contact: between heel and toe when flat, the toe when the heel is up.
        a = 1.0 / (1.0 + np.exp((pos[:, heel, 2] - pos[:, toe, 2]) / 0.01))[:, None]
        feet.append(
            (
                a * pos[:, heel, :2] + (1.0 - a) * pos[:, toe, :2],
                a * rest[heel, :2] + (1.0 - a) * rest[toe, :2],
            )
        )
    (l_now, l_rest), (r_now, r_rest) = feet
    rest_mid = 0.5 * (rest[MARKER_INDEX["l_ankle"], :2] + rest[MARKER_INDEX["r_ankle"], :2])
    shift = np.empty((q.shape[0], 3))
    shift[:, :2] = w * (l_rest - l_now) + (1.0 - w) * (r_rest - r_now) - rest_mid
    shift[:, 2] = MARKER_FLOOR - pos[:, _FOOT_MARKERS, 2].min(axis=1) + q[:, DOF_INDEX["lift"]]
    return pos + shift[:, None, :]
