"""Readers for the public datasets under ``shared/data`` (see each folder's SOURCE.txt).

Each returns :class:`~streamrec.recording.Recording` objects with times in seconds from 0
and, where the units are known, positions in metres. Any problem with a file raises
:class:`~streamrec.errors.RecordingError` naming it.

* Gesture Phase Segmentation (UCI): :func:`read_gesture_phase`.
* MSRC-12 Kinect gestures: :func:`read_msrc12`, :func:`read_msrc12_tags`,
  :func:`read_msrc12_take`.
* MSR Action3D skeletons: :func:`read_msr_action3d`, :func:`msr_action3d_info`.
* Kinder-Gator (Kinect v1, free-form motions, one trial a file): :func:`read_kindergator`,
  :func:`kindergator_info`.
"""

from __future__ import annotations

import csv
import io
import logging
import os
import re
from pathlib import Path

import numpy as np

from streamrec.errors import RecordingError
from streamrec.formats.csv import read_text, require_file
from streamrec.recording import Recording

logger = logging.getLogger(__name__)

#: Kinect SDK v1 skeleton joints in ``NUI_SKELETON_POSITION_INDEX`` order (NuiSkeleton.h).
KINECT_V1_JOINTS: tuple[str, ...] = (
    "HipCenter",
    "Spine",
    "ShoulderCenter",
    "Head",
    "ShoulderLeft",
    "ElbowLeft",
    "WristLeft",
    "HandLeft",
    "ShoulderRight",
    "ElbowRight",
    "WristRight",
    "HandRight",
    "HipLeft",
    "KneeLeft",
    "AnkleLeft",
    "FootLeft",
    "HipRight",
    "KneeRight",
    "AnkleRight",
    "FootRight",
)


def _recording(
    p: Path, positions: np.ndarray, times: np.ndarray, markers: tuple[str, ...], fps: float
) -> Recording:
    """A Recording named after ``p`` (units 'm'); its complaints are prefixed with ``p``."""
    try:
        return Recording(positions, times, markers, fps, "m", p.stem)
    except RecordingError as exc:
        raise RecordingError(f"{p}: {exc}") from exc


# --- Gesture Phase Segmentation (UCI) ------------------------------------------------------

GESTURE_PHASE_MARKERS: tuple[str, ...] = (
    "left_hand",
    "right_hand",
    "head",
    "spine",
    "left_wrist",
    "right_wrist",
)
GESTURE_PHASES: tuple[str, ...] = ("Rest", "Preparation", "Stroke", "Hold", "Retraction")
_GESTURE_HEADER = [
    f"{prefix}{axis}" for prefix in ("lh", "rh", "h", "s", "lw", "rw") for axis in "xyz"
] + ["timestamp", "phase"]
_PHASE_ALIASES = {"Preparação": "Preparation"}
#: The recorder's nominal rate (Kinect v1); the files' median step is 31-33 ms.
GESTURE_PHASE_FPS = 30.0


def _gesture_clock_ms(p: Path, stamps: np.ndarray, line_nos: list[int]) -> np.ndarray:
    """Milliseconds from the files' clock readings ``[H]MMSSmmm``, unwrapping hour roll-overs."""
    minutes = (stamps // 100_000) % 100
    sec_ms = stamps % 100_000
    bad = (stamps < 0) | (minutes >= 60) | (sec_ms >= 60_000)
    if bad.any():
        row = int(np.argmax(bad))
        raise RecordingError(
            f"{p}: timestamp {stamps[row]} at line {line_nos[row]} is not a clock reading "
            "MMSSmmm (minutes, seconds, milliseconds)"
        )
    ms = (stamps // 10_000_000 * 60 + minutes) * 60_000 + sec_ms
    # A clock without an hour field goes 59:59.999 -> 00:00.000; undo such jumps.
    wraps = np.concatenate([[0], np.cumsum(np.diff(ms) < -30 * 60_000)])
    return ms + wraps * 3_600_000


def read_gesture_phase(path: str | os.PathLike[str]) -> tuple[Recording, np.ndarray]:
    """One ``*_raw.csv`` of the UCI Gesture Phase Segmentation set, and its per-frame phases.

    Markers: left_hand, right_hand, head, spine, left_wrist, right_wrist. **Units are not
    metres and are kept as given**: data_description.txt only says "position (x
    coordinate)". x and y look like image-plane coordinates (y grows downwards: the head's
    y is smaller than the spine's; b1 has x clamped at exactly 0 at the frame edge), z
    looks like depth in metres (1.2-3.0). ``Recording.units`` is nominally ``'m'``.

    The ``timestamp`` column is a clock reading ``MMSSmmm`` (minutes*100000 +
    seconds*1000 + ms), not a millisecond count: read as plain milliseconds, every minute
    boundary (5 of the 7 files) would look like a 40 s gap. It is decoded to seconds and
    rebased to start at 0. Frames whose time does not exceed the previous kept frame
    (duplicates) are dropped and counted in a warning logged on this module's logger (the
    seven public files have none). ``fps`` is the nominal 30 Hz of Kinect v1.

    Phases are the strings Rest, Preparation, Stroke, Hold, Retraction (``'Preparação'``,
    once in b1, is normalised; the UTF-8 byte-order mark of b1 is dropped).
    """
    p = require_file(path)
    rows = list(csv.reader(io.StringIO(read_text(p), newline="")))
    if not rows:
        raise RecordingError(f"{p}: empty file")
    header = [c.strip() for c in rows[0]]
    if header != _GESTURE_HEADER:
        raise RecordingError(f"{p}: bad header {header}: expected {','.join(_GESTURE_HEADER)}")
    values: list[list[float]] = []
    stamps: list[int] = []
    phases: list[str] = []
    line_nos: list[int] = []
    for line_no, row in enumerate(rows[1:], start=2):
        if not row or (len(row) == 1 and not row[0].strip()):
            continue
        if len(row) != len(_GESTURE_HEADER):
            raise RecordingError(
                f"{p}: row {line_no} has {len(row)} cells, expected {len(_GESTURE_HEADER)}"
            )
        try:
            values.append([float(c) for c in row[:18]])
            stamps.append(int(row[18]))
        except ValueError:
            raise RecordingError(f"{p}: non-numeric cell at line {line_no}: {row[:19]}") from None
        phase = _PHASE_ALIASES.get(row[19].strip(), row[19].strip())
        if phase not in GESTURE_PHASES:
            raise RecordingError(
                f"{p}: unknown phase {row[19]!r} at line {line_no}: expected one of "
                f"{', '.join(GESTURE_PHASES)}"
            )
        phases.append(phase)
        line_nos.append(line_no)
    if len(values) < 2:
        raise RecordingError(f"{p}: {len(values)} frame(s); a recording needs at least 2")

    ms = _gesture_clock_ms(p, np.array(stamps, dtype=np.int64), line_nos)
    running_max = np.maximum.accumulate(ms)
    keep = np.concatenate([[True], ms[1:] > running_max[:-1]])
    dropped = int((~keep).sum())
    if dropped:
        logger.warning(
            "%s: dropped %d of %d frames whose timestamp does not increase", p, dropped, len(ms)
        )
    positions = np.array(values, dtype=np.float64)[keep].reshape(-1, 6, 3)
    times = (ms[keep] - ms[0]) / 1000.0
    recording = _recording(p, positions, times, GESTURE_PHASE_MARKERS, GESTURE_PHASE_FPS)
    return recording, np.array(phases, dtype=np.str_)[keep]


# --- MSRC-12 --------------------------------------------------------------------------------

#: MSRC-12 joints: the Kinect SDK v1 order (the dataset's MATLAB tools index the columns
#: with the SDK's NUI_SKELETON_POSITION_* constants).
MSRC12_JOINTS = KINECT_V1_JOINTS
MSRC12_FPS = 30.0
#: XQPCTick -> csv microseconds: ``(tick*1000 + 49875/2) / 49875`` (Nowozin's MSRC-12
#: MATLAB loader ``load_tagstream.m`` calls the result ``timestamp_usec``).
_TICKS_PER_MS = 49875


def _load_msrc12(p: Path) -> tuple[np.ndarray, np.ndarray]:
    """Time stamps (int64 microseconds) and ``(T, 20, 4)`` joint values of an MSRC-12 csv."""
    try:
        data = np.loadtxt(p, dtype=np.float64, ndmin=2)
    except ValueError as exc:
        raise RecordingError(f"{p}: not an MSRC-12 skeleton file: {exc}") from exc
    except OSError as exc:
        raise RecordingError(f"{p}: cannot read: {exc.strerror or exc}") from exc
    expected = 1 + 4 * len(MSRC12_JOINTS)
    if data.shape[0] == 0:
        raise RecordingError(f"{p}: no frames")
    if data.shape[1] != expected:
        raise RecordingError(
            f"{p}: wrong shape: rows have {data.shape[1]} values, expected {expected} "
            "(time, then x y z w for 20 joints)"
        )
    return data[:, 0].astype(np.int64), data[:, 1:].reshape(-1, len(MSRC12_JOINTS), 4)


def msrc12_start_us(csv_path: str | os.PathLike[str]) -> int:
    """Time stamp (microseconds) of the first row of an MSRC-12 csv: time 0 of its Recording."""
    p = require_file(csv_path)
    return int(_load_msrc12(p)[0][0])


def read_msrc12(csv_path: str | os.PathLike[str]) -> Recording:
    """One MSRC-12 sequence (``.csv``): 20 Kinect v1 joints at a nominal 30 Hz, metres.

    Rows are ``time x y z w`` x 20 joints (space separated) in :data:`MSRC12_JOINTS`
    order; ``time`` is microseconds and is rebased so the first row is 0 (use
    :func:`msrc12_start_us` or :func:`read_msrc12_take` to put tags on this clock). ``w``
    is the Kinect SDK ``Vector4.w`` of the joint position (1.0 on every tracked frame
    here) and is dropped. Joints whose four values are all 0 -- the leading rows before the
    skeleton is acquired -- are NaN.
    """
    p = require_file(csv_path)
    stamps, joints = _load_msrc12(p)
    steps = np.diff(stamps)
    if (steps <= 0).any():
        row = int(np.argmax(steps <= 0)) + 1
        raise RecordingError(f"{p}: times not increasing at line {row + 1}")
    positions = joints[:, :, :3].copy()
    positions[np.all(joints == 0, axis=2)] = np.nan
    times = (stamps - stamps[0]) / 1e6
    return _recording(p, positions, times, MSRC12_JOINTS, MSRC12_FPS)


def read_msrc12_tags(
    tagstream_path: str | os.PathLike[str], recording_t0_us: int
) -> list[tuple[float, str]]:
    """Gesture action points of a ``.tagstream`` as ``(time_s, gesture_name)``.

    ``time_s`` is on the clock of the Recording whose first csv row is at
    ``recording_t0_us`` microseconds (see :func:`msrc12_start_us`). Each tag is one
    action point (roughly mid-gesture), not a start/end interval.
    """
    p = require_file(tagstream_path)
    lines = read_text(p).splitlines()
    if not lines or lines[0].strip() != "XQPCTick;Tag":
        found = lines[0].strip() if lines else ""
        raise RecordingError(f"{p}: bad header {found!r}: expected 'XQPCTick;Tag'")
    tags = []
    for line_no, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        tick, sep, name = line.partition(";")
        if not sep or not name.strip() or not tick.strip().isdigit():
            raise RecordingError(f"{p}: bad tag at line {line_no}: expected '<tick>;<gesture>'")
        usec = (int(tick) * 1000 + _TICKS_PER_MS // 2) // _TICKS_PER_MS
        tags.append(((usec - recording_t0_us) / 1e6, name.strip()))
    return tags


def read_msrc12_take(
    csv_path: str | os.PathLike[str],
) -> tuple[Recording, list[tuple[float, str]]]:
    """An MSRC-12 sequence and the tags of its sibling ``.tagstream`` on the same clock.

    Raises RecordingError if a tag falls outside the recording (mismatched files).
    """
    p = require_file(csv_path)
    recording = read_msrc12(p)
    tag_path = p.with_suffix(".tagstream")
    tags = read_msrc12_tags(tag_path, msrc12_start_us(p))
    for time_s, name in tags:
        if not 0.0 <= time_s <= recording.duration:
            raise RecordingError(
                f"{tag_path}: tag {name!r} at {time_s:.3f} s lies outside {p.name} "
                f"(0 to {recording.duration:.3f} s)"
            )
    return recording, tags


# --- MSR Action3D ---------------------------------------------------------------------------

#: MSR Action3D joint order, with Kinect SDK v1 names. The files do not document it; this is
#: the order Vemulapalli et al.'s skeletal-quads code uses for MSRAction3D (it reorders
#: Kinect SDK skeletons with [5 9 3 2 13 17 1 6 10 7 11 8 12 14 18 15 19 16 20 4] to match),
#: and the geometry of the files agrees (row 19 is highest, rows 17/18 lowest; the
#: Left/Right x ordering matches MSRC-12's SDK skeletons).
MSR_ACTION3D_JOINTS: tuple[str, ...] = tuple(
    KINECT_V1_JOINTS[i - 1]
    for i in (5, 9, 3, 2, 13, 17, 1, 6, 10, 7, 11, 8, 12, 14, 18, 15, 19, 16, 20, 4)
)
#: Nominal frame rate of MSR Action3D (Li, Zhang & Liu 2010: depth maps at about 15 fps).
MSR_ACTION3D_FPS = 15.0
MSR_ACTION3D_ACTIONS: dict[int, str] = {
    1: "high arm wave",
    2: "horizontal arm wave",
    3: "hammer",
    4: "hand catch",
    5: "forward punch",
    6: "high throw",
    7: "draw X",
    8: "draw tick",
    9: "draw circle",
    10: "hand clap",
    11: "two hand wave",
    12: "side boxing",
    13: "bend",
    14: "forward kick",
    15: "side kick",
    16: "jogging",
    17: "tennis swing",
    18: "tennis serve",
    19: "golf swing",
    20: "pickup and throw",
}
_MSR_NAME = re.compile(r"a(\d{2})_s(\d{2})_e(\d{2})(?:_skeleton3D)?$")


def msr_action3d_info(path: str | os.PathLike[str]) -> tuple[int, int, int]:
    """``(action, subject, repetition)`` from a file name ``aAA_sSS_eEE_skeleton3D.txt``."""
    p = Path(path)
    match = _MSR_NAME.fullmatch(p.name.removesuffix(".txt"))
    if match is None:
        raise RecordingError(f"{p}: file name is not of the form aAA_sSS_eEE_skeleton3D.txt")
    action, subject, repetition = (int(g) for g in match.groups())
    if action not in MSR_ACTION3D_ACTIONS:
        raise RecordingError(f"{p}: action {action} is not one of MSR Action3D's 1-20")
    return action, subject, repetition


def read_msr_action3d(path: str | os.PathLike[str]) -> Recording:
    """One MSR Action3D clip (``real_world_coordinates/*_skeleton3D.txt``), metres, 15 fps.

    Rows are ``x y z c``, 20 rows per frame, joints in :data:`MSR_ACTION3D_JOINTS` order
    (Kinect SDK v1 names; see there for the evidence). ``c`` (a 0-1 confidence) is
    dropped: positions with c=0 still look plausible. Joints at exactly (0, 0, 0) --
    whole frames where no skeleton was found -- are NaN. Times are ``frame / 15``.
    """
    p = require_file(path)
    try:
        data = np.loadtxt(p, dtype=np.float64, ndmin=2)
    except ValueError as exc:
        raise RecordingError(f"{p}: not an MSR Action3D skeleton file: {exc}") from exc
    except OSError as exc:
        raise RecordingError(f"{p}: cannot read: {exc.strerror or exc}") from exc
    n_joints = len(MSR_ACTION3D_JOINTS)
    if data.shape[1] != 4 or data.shape[0] == 0 or data.shape[0] % n_joints:
        raise RecordingError(
            f"{p}: wrong shape: {data.shape[0]} rows of {data.shape[1]} values, expected "
            f"rows of 'x y z c' in groups of {n_joints} per frame"
        )
    positions = data[:, :3].reshape(-1, n_joints, 3).copy()
    positions[np.all(positions == 0, axis=2)] = np.nan
    times = np.arange(positions.shape[0], dtype=np.float64) / MSR_ACTION3D_FPS
    return _recording(p, positions, times, MSR_ACTION3D_JOINTS, MSR_ACTION3D_FPS)


# --- Kinder-Gator -----------------------------------------------------------------------------

#: The trial files' nominal rate (Kinect v1; their timestamps are about 32 ms apart).
KINDERGATOR_FPS = 30.0
_KINDERGATOR_NAME = re.compile(r"POSE-p(\d+)_(\d+)-(.+?)-?-(\d+)$")
#: Each intense form ("... as fast / high / far as you can") and the motion it is a form of:
#: they differ mostly in effort, not in shape (the dataset's SOURCE.txt).
KINDERGATOR_INTENSE: dict[str, str] = {
    "Walk-in-place-as-fast-as-you-can": "Walk-in-place",
    "Run-in-place-as-fast-as-you-can": "Run-in-place",
    "Jump-as-high-as-you-can": "Jump",
    "Kick-a-ball-as-far-as-you-can": "Kick-a-ball",
    "Kick-a-ball-as-far-as-you-can-with-the-other-leg": "Kick-a-ball-with-the-other-leg",
    "Throw-a-ball-as-far-as-you-can": "Throw-a-ball",
    "Throw-a-ball-as-far-as-you-can-with-the-other-arm": "Throw-a-ball-with-your-other-arm",
}


def kindergator_info(
    path: str | os.PathLike[str], *, merge_intense: bool = True
) -> tuple[str, int, int]:
    """``(motion, participant, order)`` from a trial's file name
    ``POSE-p<ID>_<NN>-<Motion-name>-<unix-ms>.csv``: the motion as a label (``raise your
    hand``; with ``merge_intense``, an intense form is labelled as its base motion:
    :data:`KINDERGATOR_INTENSE`), the participant, the order in which they performed it."""
    p = Path(path)
    match = _KINDERGATOR_NAME.fullmatch(p.name.removesuffix(".csv"))
    if match is None:
        raise RecordingError(
            f"{p}: file name is not of the form POSE-p<ID>_<NN>-<Motion-name>-<unix-ms>.csv"
        )
    participant, order, motion, _ = match.groups()
    motion = motion.rstrip("-")
    if merge_intense:
        motion = KINDERGATOR_INTENSE.get(motion, motion)
    return motion.replace("-", " ").lower(), int(participant), int(order)


def read_kindergator(path: str | os.PathLike[str]) -> Recording:
    """One Kinder-Gator trial: the 20 Kinect v1 joints (:data:`KINECT_V1_JOINTS`) in metres,
    times in seconds from the first row's timestamp (milliseconds in the file). The
    columns after the joints (user id, action name) are ignored."""
    p = require_file(path)
    text = read_text(p)
    rows = list(csv.reader(io.StringIO(text)))
    expected = ["Timestamp"] + [f"{j}{a}" for j in KINECT_V1_JOINTS for a in "XYZ"]
    if not rows or rows[0][: len(expected)] != expected:
        raise RecordingError(
            f"{p}: not a Kinder-Gator trial: the header must begin Timestamp,HipCenterX,..."
        )
    body = [r for r in rows[1:] if r]
    if not body:
        raise RecordingError(f"{p}: no frames")
    try:
        data = np.array([[float(v) for v in r[: len(expected)]] for r in body], dtype=np.float64)
    except ValueError as exc:
        raise RecordingError(f"{p}: a value is not a number: {exc}") from exc
    if data.shape[1] != len(expected):
        raise RecordingError(f"{p}: a row has fewer than {len(expected)} values")
    stamps = _spread_repeats(data[:, 0])
    if np.any(np.diff(stamps) <= 0):
        raise RecordingError(f"{p}: timestamps go back")
    times = (stamps - stamps[0]) / 1000.0
    positions = data[:, 1:].reshape(-1, len(KINECT_V1_JOINTS), 3)
    return _recording(p, positions, times, KINECT_V1_JOINTS, KINDERGATOR_FPS)


def _spread_repeats(stamps: np.ndarray) -> np.ndarray:
    """Timestamps where a run of repeated ones (40 of the 579 trials have a few: rows with
    their own positions, stamped alike) is spread evenly up to the next stamp (the last
    run: at the median step)."""
    out = stamps.astype(np.float64).copy()
    steps = np.diff(out)
    step = float(np.median(steps[steps > 0])) if np.any(steps > 0) else 1.0
    i = 0
    while i < len(out):
        j = i
        while j + 1 < len(out) and out[j + 1] == out[i]:
            j += 1
        if j > i:
            nxt = out[j + 1] if j + 1 < len(out) else out[i] + (j - i + 1) * step
            out[i : j + 1] = out[i] + (nxt - out[i]) * np.arange(j - i + 1) / (j - i + 1)
        i = j + 1
    return out
