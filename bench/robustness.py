"""How recognition holds when the test performers differ in ways the hidden sets will:
sensor jitter, lost joints, a joint never seen, body size and proportions, tempo and
frame rate.

Each condition changes every *test* clip the same seeded way (the model, trained on the
clean training clips, stays as it is), and the clip accuracy is printed beside the DTW
baseline's on the same changed clips. Used by ``bench/eval_real.py`` (section 6); on its
own: ``python bench/robustness.py [--data DIR]``.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

warnings.filterwarnings("ignore", message="nopython is set for njit")
sys.path.insert(0, str(Path(__file__).resolve().parent))

from dtw_baseline import DtwBaseline  # noqa: E402

from streamrec.formats.datasets import MSR_ACTION3D_ACTIONS  # noqa: E402
from streamrec.model import Model  # noqa: E402
from streamrec.recording import Recording  # noqa: E402

Perturb = Callable[[Recording, np.random.Generator], Recording]


def with_positions(rec: Recording, positions: np.ndarray) -> Recording:
    return Recording(positions, rec.times, rec.markers, rec.fps, rec.units, rec.name)


def resampled(rec: Recording, speed: float, rate: float = 1.0) -> Recording:
    """``rec`` played ``speed`` times as fast, sampled at ``rate`` times its frame rate
    (every coordinate interpolated linearly; a missing one stays missing)."""
    t = rec.times - rec.times[0]
    fps = rec.fps * rate
    n = max(3, round(float(t[-1]) / speed * fps) + 1)
    src = np.minimum(np.arange(n) / fps * speed, t[-1])
    flat = rec.positions.reshape(len(t), -1)
    out = np.empty((n, flat.shape[1]))
    for j in range(flat.shape[1]):
        ok = np.isfinite(flat[:, j])
        out[:, j] = np.interp(src, t[ok], flat[ok, j]) if ok.sum() >= 2 else np.nan
    times = rec.times[0] + np.arange(n) / fps
    return Recording(out.reshape(n, *rec.positions.shape[1:]), times, rec.markers, fps,
                     rec.units, rec.name)  # fmt: skip


def scaled(rec: Recording, factor: float) -> Recording:
    """``rec`` of a performer ``factor`` times as big (about the clip's centroid)."""
    c = np.nanmean(rec.positions, axis=(0, 1))
    return with_positions(rec, (rec.positions - c) * factor + c)


#: Kinect v1 bones, child -> parent, root to leaves (the order rebuilds parents first)
KINECT_V1_BONES = {
    "Spine": "HipCenter", "ShoulderCenter": "Spine", "Head": "ShoulderCenter",
    "ShoulderLeft": "ShoulderCenter", "ElbowLeft": "ShoulderLeft", "WristLeft": "ElbowLeft",
    "HandLeft": "WristLeft", "ShoulderRight": "ShoulderCenter", "ElbowRight": "ShoulderRight",
    "WristRight": "ElbowRight", "HandRight": "WristRight", "HipLeft": "HipCenter",
    "KneeLeft": "HipLeft", "AnkleLeft": "KneeLeft", "FootLeft": "AnkleLeft",
    "HipRight": "HipCenter", "KneeRight": "HipRight", "AnkleRight": "KneeRight",
    "FootRight": "AnkleRight",
}  # fmt: skip


def child_proportions(rec: Recording) -> Recording:
    """``rec`` of a performer of a young child's proportions: every bone keeps its
    direction, frame by frame, and is scaled as a six-year-old's against an adult's (the
    head 0.85x, the torso 0.65x, the arms 0.6x, the legs 0.55x), so that the limbs are
    shorter against the torso, not only the body smaller."""
    pos = rec.positions
    out = pos.copy()
    idx = {m: k for k, m in enumerate(rec.markers)}
    for child, parent in KINECT_V1_BONES.items():
        c, p = idx[child], idx[parent]
        if child == "Head":
            f = 0.85
        elif any(k in child for k in ("Elbow", "Wrist", "Hand")):
            f = 0.6
        elif any(k in child for k in ("Knee", "Ankle", "Foot")):
            f = 0.55
        else:
            f = 0.65
        out[:, c] = out[:, p] + f * (pos[:, c] - pos[:, p])
    return with_positions(rec, out)


def jittered(rec: Recording, rng: np.random.Generator, sd_m: float) -> Recording:
    return with_positions(rec, rec.positions + rng.normal(scale=sd_m, size=rec.positions.shape))


def dropped(rec: Recording, rng: np.random.Generator, share: float) -> Recording:
    """Each joint missing in ``share`` of the frames, independently."""
    pos = rec.positions.copy()
    pos[rng.random(pos.shape[:2]) < share] = np.nan
    return with_positions(rec, pos)


def never_seen(rec: Recording, marker: str) -> Recording:
    pos = rec.positions.copy()
    pos[:, rec.markers.index(marker)] = np.nan
    return with_positions(rec, pos)


CONDITIONS: dict[str, Perturb] = {
    "as recorded": lambda r, g: r,
    "jitter 2 cm (each coordinate, each frame)": lambda r, g: jittered(r, g, 0.02),
    "10 % of joints lost (each frame)": lambda r, g: dropped(r, g, 0.10),
    "left hand never seen": lambda r, g: never_seen(r, "HandLeft"),
    "body 0.8x": lambda r, g: scaled(r, 0.8),
    "body 1.25x": lambda r, g: scaled(r, 1.25),
    "a child's proportions (shorter limbs)": lambda r, g: child_proportions(r),
    "tempo 0.7x (slower)": lambda r, g: resampled(r, 0.7),
    "tempo 1.4x (faster)": lambda r, g: resampled(r, 1.4),
    "30 Hz (resampled from 15)": lambda r, g: resampled(r, 1.0, 2.0),
}


def clip_accuracy(
    model: Model, base: DtwBaseline, clips: Sequence[tuple[int, Recording]], method: str
) -> tuple[float, float]:
    """``(ours, baseline)``: the share of ``(action, clip)`` whose best detection (lowest
    score; none: wrong) has the clip's action."""
    from eval_real import body_detections

    ok = okb = 0
    for a, rec in clips:
        dets = body_detections(model, rec, method)
        ok += bool(dets) and min(dets, key=lambda d: d.score).label == MSR_ACTION3D_ACTIONS[a]
        okb += base.classify(rec) == MSR_ACTION3D_ACTIONS[a]
    return ok / len(clips), okb / len(clips)


def robustness(
    model: Model,
    base: DtwBaseline,
    test: Sequence[tuple[int, Recording]],
    out: dict[str, Any],
    method: str = "pose",
    seed: int = 0,
) -> None:
    """Print and store (``out["robustness"]``) the clip accuracy under every condition."""
    print(f"\nrobustness: the {len(test)} MSR test clips changed, the model as trained "
          f"(method {method}); clip accuracy")  # fmt: skip
    print(f"  {'condition':44s} {'ours':>7s} {'baseline':>9s}")
    res = {}
    for name, perturb in CONDITIONS.items():
        rng = np.random.default_rng(seed)
        changed = [(a, perturb(rec, rng)) for a, rec in test]
        ours, theirs = clip_accuracy(model, base, changed, method)
        res[name] = {"ours": ours, "baseline": theirs}
        print(f"  {name:44s} {100 * ours:6.1f}% {100 * theirs:8.1f}%", flush=True)
    out["robustness"] = res


def main(argv: Sequence[str] | None = None) -> int:
    from eval_real import DEFAULT_DATA, TRAIN_SUBJECTS, clip_take, load_msr

    from streamrec.training.trainer import TrainOptions, train

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, default=DEFAULT_DATA)
    args = ap.parse_args(argv)
    if not (args.data / "msr_action3d_subset").is_dir():
        print(f"no shared data at {args.data} (set STREAMREC_SHARED_DATA); nothing to do")
        return 0
    clips = load_msr(args.data)
    takes = [clip_take(a, rec) for a, s, _, rec in clips if s in TRAIN_SUBJECTS]
    model = train(takes, TrainOptions())
    base = DtwBaseline().fit(takes)
    robustness(model, base, [(a, rec) for a, s, _, rec in clips if s not in TRAIN_SUBJECTS], {})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
