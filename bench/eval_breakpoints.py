"""Evaluate segmenter breakpoints against the annotated gesture phases of real Kinect capture.

Run ``python bench/eval_breakpoints.py [--json OUT]``. Data: every ``*_raw.csv`` of the UCI
Gesture Phase Segmentation set (``/work/shared/data/gesture_phase_segmentation_uci``): six
points (hands, wrists, head, spine) at about 30 Hz, each frame annotated with a phase (Rest,
Preparation, Stroke, Hold, Retraction). A *phase change* is a frame whose phase differs from
the previous frame's (its time is that first frame of the new phase).

The segmenter runs with DEFAULT ``SegmenterOptions`` on every file (nothing is tuned per
file), body parts = the two hands and two wrists. Two alternative global settings are
reported too, applied identically to every file and labelled as such. For each file and
overall it reports phase changes, breakpoints (soft + hard, without the trivial ones at the
first and last frame of the file) per part and as a union over the four parts (a breakpoint
closer than 100 ms to the previous kept one is merged into it), the share of phase changes
with a union breakpoint within 100 ms / 200 ms, breakpoints per phase change, and the same
share for a chance baseline: as many breakpoints as the union has, on frames drawn uniformly
at random (seeded), averaged over ``--trials`` draws. Transitions (e.g. Rest->Preparation)
are ranked by how well they are caught.

Units: the dataset does not state them. ``read_gesture_phase`` keeps them as given; x and y
look like image-plane units, z like depth in metres. The script measures the scale (head to
spine distance, hand speeds in Rest and Stroke, share of Rest frames the default v_min calls
moving) and says what that means for the thresholds, which are in metres; it does not
rescale the data.
"""

from __future__ import annotations

import argparse
import itertools
import json
import statistics
import warnings
from collections import defaultdict
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

warnings.filterwarnings("ignore", message="nopython is set for njit")

from streamrec.formats.datasets import read_gesture_phase  # noqa: E402
from streamrec.kernels import breakpoints as kb  # noqa: E402
from streamrec.recording import Recording  # noqa: E402
from streamrec.stages.body_frame import BodyFrame, BodyFrameOptions  # noqa: E402
from streamrec.stages.segmenter import Segmenter, SegmenterOptions  # noqa: E402

DATA_DIR = Path("/work/shared/data/gesture_phase_segmentation_uci")
PARTS = ("left_hand", "right_hand", "left_wrist", "right_wrist")
MERGE_S = 0.100
TOLERANCES = (0.100, 0.200)
EPS = 1e-9  # frame times are whole milliseconds; compare distances with a little slack
#: Rough length of the head-to-spine vector of an adult (Kinect v1 Head to Spine joint).
HEAD_SPINE_M = (0.45, 0.6)
SETTINGS: dict[str, SegmenterOptions] = {
    "default": SegmenterOptions(),
    "alt: v_min=0.05": SegmenterOptions(v_min=0.05),
    "alt: v_min=0.5, var_min=2.5e-4": SegmenterOptions(v_min=0.5, var_min=2.5e-4),
    # the recognizer's own answer to unknown units: spine-relative positions scaled so
    # the head-spine distance is 0.5 m, then the default thresholds
    "alt: body frame (spine origin, head-spine = 0.5 m)": SegmenterOptions(),
}
BODY_FRAME = BodyFrameOptions(root="spine", size=("head", "spine"), up="y")


def in_body_frame(rec: Recording) -> Recording:
    """The recording's parts relative to the spine, scaled by the measured head-spine size."""
    bf = BodyFrame(rec.markers, PARTS, rec.fps, BODY_FRAME)
    return Recording(
        bf.update_block(rec.positions, rec.times), rec.times, PARTS, rec.fps, name=rec.name
    )


# --- data ----------------------------------------------------------------------------------


def phase_changes(phases: np.ndarray) -> tuple[np.ndarray, list[str]]:
    """Frames where the phase differs from the previous frame's, and ``'A->B'`` for each."""
    idx = np.nonzero(phases[1:] != phases[:-1])[0] + 1
    return idx, [f"{phases[i - 1]}->{phases[i]}" for i in idx]


def velocity(rec: Recording, marker: str, opts: SegmenterOptions) -> np.ndarray:
    """Per-axis velocity as the segmenter defines it (centred moving average of half width
    h, central differences), within runs split at frame steps longer than ``max_gap_s``."""
    x = rec.positions[:, rec.markers.index(marker)]
    t = rec.times
    h = opts.frames(rec.fps)["h"]
    v = np.zeros_like(x)
    cuts = np.concatenate([[0], np.nonzero(np.diff(t) > opts.max_gap_s)[0] + 1, [t.size]])
    for r0, r1 in itertools.pairwise(cuts):
        xs, ts = x[r0:r1], t[r0:r1]
        n = r1 - r0
        if n < 2:
            continue
        c = np.concatenate([np.zeros((1, 3)), np.cumsum(xs, axis=0)])
        lo = np.maximum(np.arange(n) - h, 0)
        hi = np.minimum(np.arange(n) + h, n - 1)
        s = (c[hi + 1] - c[lo]) / (hi - lo + 1)[:, None]
        a = np.concatenate([[0], np.arange(n - 2), [n - 2]])
        b = np.concatenate([[1], np.arange(2, n), [n - 1]])
        v[r0:r1] = (s[b] - s[a]) / (ts[b] - ts[a])[:, None]
    return v


def scale_report(rec: Recording, phases: np.ndarray, opts: SegmenterOptions) -> dict[str, Any]:
    """What scale the data has: head-spine distance, hand speeds per phase, moving share."""
    pos = rec.positions
    head, spine = pos[:, rec.markers.index("head")], pos[:, rec.markers.index("spine")]
    out: dict[str, Any] = {
        "head_spine_xy": float(np.median(np.linalg.norm((head - spine)[:, :2], axis=1))),
        "head_spine_z": float(np.median(np.abs(head - spine)[:, 2])),
        "z_range": [float(np.nanmin(pos[..., 2])), float(np.nanmax(pos[..., 2]))],
    }
    for phase in ("Rest", "Stroke"):
        sel = phases == phase
        speeds, axes, moving = [], [], []
        for m in ("left_hand", "right_hand"):
            v = velocity(rec, m, opts)[sel]
            speeds.append(np.linalg.norm(v, axis=1))
            axes.append(np.abs(v))
            moving.append(np.any(np.abs(v) >= opts.v_min, axis=1))
        sp, ax, mv = np.concatenate(speeds), np.concatenate(axes), np.concatenate(moving)
        out[phase] = {
            "frames": int(sel.sum()),
            "median_speed": float(np.median(sp)) if sp.size else float("nan"),
            "median_abs_v_xyz": [float(a) for a in np.median(ax, axis=0)] if sp.size else [],
            "moving_share": float(mv.mean()) if sp.size else float("nan"),
        }
    return out


# --- breakpoints and scoring ---------------------------------------------------------------


def segment(rec: Recording, opts: SegmenterOptions) -> dict[str, list[tuple[int, int]]]:
    """``(frame, kind)`` of every breakpoint per part, without the file's first/last frame."""
    seg = Segmenter(rec.markers, rec.fps, opts, PARTS, keep_breakpoints=True)
    seg.update_block(rec.positions, rec.times)
    seg.flush()
    last = rec.times.size - 1
    out: dict[str, list[tuple[int, int]]] = {p: [] for p in PARTS}
    for bp in seg.breakpoints:
        if 0 < bp.frame < last:
            out[bp.part].append((bp.frame, bp.kind))
    return out


def merge(times: np.ndarray) -> np.ndarray:
    """Sorted times with any time within MERGE_S of the last kept one dropped."""
    kept: list[float] = []
    for t in np.sort(times):
        if not kept or t - kept[-1] > MERGE_S + EPS:
            kept.append(float(t))
    return np.array(kept)


def hits(bp_times: np.ndarray, change_times: np.ndarray, tol: float) -> np.ndarray:
    """For each phase change, whether a breakpoint lies within ``tol`` seconds."""
    if bp_times.size == 0:
        return np.zeros(change_times.size, bool)
    bp = np.sort(bp_times)
    j = np.searchsorted(bp, change_times)
    left = np.abs(change_times - bp[np.clip(j - 1, 0, bp.size - 1)])
    right = np.abs(bp[np.clip(j, 0, bp.size - 1)] - change_times)
    return np.minimum(left, right) <= tol + EPS


def chance(
    n_bp: int,
    times: np.ndarray,
    change_times: np.ndarray,
    trials: int,
    seed: int,
    spaced: bool = False,
) -> tuple[dict[float, np.ndarray], float]:
    """Per phase change, the probability that one of ``n_bp`` random frames is within each
    tolerance; and the mean number placed.

    Frames are drawn uniformly (the file's first and last frame excluded), without
    replacement. ``spaced``: like the union, no two closer than MERGE_S -- frames are tried
    in random order and kept if no kept one is that close, until ``n_bp`` are kept (random
    sequential packing; fewer if it jams).
    """
    rng = np.random.default_rng(seed)
    inner = times[1:-1]
    acc = {tol: np.zeros(change_times.size) for tol in TOLERANCES}
    n_bp = min(n_bp, inner.size)
    lo = np.searchsorted(inner, inner - MERGE_S - EPS, side="left")
    hi = np.searchsorted(inner, inner + MERGE_S + EPS, side="right")
    placed = 0
    for _ in range(trials):
        if spaced:
            blocked = np.zeros(inner.size, bool)
            chosen: list[int] = []
            for i in rng.permutation(inner.size).tolist():
                if not blocked[i]:
                    chosen.append(i)
                    blocked[lo[i] : hi[i]] = True
                    if len(chosen) == n_bp:
                        break
            pick = inner[chosen]
        else:
            pick = inner[rng.choice(inner.size, size=n_bp, replace=False)]
        placed += pick.size
        for tol in TOLERANCES:
            acc[tol] += hits(pick, change_times, tol)
    return {tol: a / trials for tol, a in acc.items()}, placed / trials


def spaced_trials(trials: int) -> int:
    """Draws for the spaced baseline (a Python loop per draw, so fewer)."""
    return max(1, trials // 4)


def evaluate_file(
    path: Path, rec: Recording, phases: np.ndarray, opts: SegmenterOptions, trials: int, seed: int
) -> dict[str, Any]:
    times = rec.times
    idx, names = phase_changes(phases)
    ct = times[idx]
    per_part = segment(rec, opts)
    all_t = np.concatenate([times[[f for f, _ in per_part[p]]] for p in PARTS])
    union = merge(all_t)
    res: dict[str, Any] = {
        "file": path.name,
        "frames": int(times.size),
        "seconds": float(rec.duration),
        "long_steps": int((np.diff(times) > opts.max_gap_s).sum()),
        "changes": int(idx.size),
        "transitions": names,
        "union": int(union.size),
        "parts": {},
    }
    chance_u, _ = chance(union.size, times, ct, trials, seed)
    spaced_u, placed = chance(union.size, times, ct, spaced_trials(trials), seed, spaced=True)
    res["spaced_placed"] = placed
    for tol in TOLERANCES:
        key = f"{tol * 1000:.0f}ms"
        h = hits(union, ct, tol)
        res[f"hit_{key}"] = h.tolist()
        res[f"chance_{key}"] = chance_u[tol].tolist()
        res[f"spaced_{key}"] = spaced_u[tol].tolist()
        # share of union breakpoints near some phase change; for a random frame, the share of
        # frames near one (its exact expectation)
        res[f"bp_near_change_{key}"] = float(hits(ct, union, tol).mean()) if union.size else 0.0
        res[f"frames_near_change_{key}"] = float(hits(ct, times[1:-1], tol).mean())
    for p in PARTS:
        frames = np.array([f for f, _ in per_part[p]], dtype=np.intp)
        soft = sum(1 for _, k in per_part[p] if k & kb.SOFT)
        h100 = hits(times[frames], ct, TOLERANCES[0])
        c100 = chance(frames.size, times, ct, max(1, trials // 4), seed + 1)[0][TOLERANCES[0]]
        res["parts"][p] = {
            "breakpoints": int(frames.size),
            "soft": int(soft),
            "hard": int(frames.size - soft),
            "hit_100ms": float(h100.mean()) if ct.size else float("nan"),
            "chance_100ms": float(c100.mean()) if ct.size else float("nan"),
        }
    return res


def summarize(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Pooled figures over files (phase changes pooled, not file averages)."""
    out: dict[str, Any] = {
        "changes": sum(r["changes"] for r in rows),
        "union": sum(r["union"] for r in rows),
        "seconds": sum(r["seconds"] for r in rows),
    }
    for key in ("100ms", "200ms"):
        h = np.concatenate([r[f"hit_{key}"] for r in rows])
        c = np.concatenate([r[f"chance_{key}"] for r in rows])
        sp = np.concatenate([r[f"spaced_{key}"] for r in rows])
        out[f"hit_{key}"] = float(h.mean())
        out[f"chance_{key}"] = float(c.mean())
        out[f"spaced_{key}"] = float(sp.mean())
        near = sum(r[f"bp_near_change_{key}"] * r["union"] for r in rows)
        out[f"bp_near_change_{key}"] = near / max(1, out["union"])
        near = sum(r[f"frames_near_change_{key}"] * r["union"] for r in rows)
        out[f"frames_near_change_{key}"] = near / max(1, out["union"])
    out["parts"] = {}
    for p in PARTS:
        n = sum(r["changes"] for r in rows)
        out["parts"][p] = {
            "breakpoints": sum(r["parts"][p]["breakpoints"] for r in rows),
            "soft": sum(r["parts"][p]["soft"] for r in rows),
            "hard": sum(r["parts"][p]["hard"] for r in rows),
            "hit_100ms": sum(r["parts"][p]["hit_100ms"] * r["changes"] for r in rows) / n,
            "chance_100ms": sum(r["parts"][p]["chance_100ms"] * r["changes"] for r in rows) / n,
        }
    trans: dict[str, dict[str, list[float]]] = defaultdict(lambda: defaultdict(list))
    for r in rows:
        for i, name in enumerate(r["transitions"]):
            for key in ("100ms", "200ms"):
                trans[name][f"hit_{key}"].append(r[f"hit_{key}"][i])
                trans[name][f"chance_{key}"].append(r[f"chance_{key}"][i])
                trans[name][f"spaced_{key}"].append(r[f"spaced_{key}"][i])
    out["by_transition"] = {
        name: {"n": len(v["hit_100ms"]), **{k: float(np.mean(x)) for k, x in v.items()}}
        for name, v in trans.items()
    }
    return out


# --- printing ------------------------------------------------------------------------------


def pct(x: float) -> str:
    return f"{100 * x:5.1f}%"


def print_scale(scales: dict[str, dict[str, Any]], opts: SegmenterOptions) -> None:
    print("== data scale (units are NOT stated by the dataset; thresholds are in metres) ==")
    head = (
        f"{'file':<11} {'head-spine':>10} {'units/m':>9} {'z range':>11} "
        f"{'hand |v| Rest':>14} {'hand |v| Stroke':>16} {'Rest |v_x|,|v_y|,|v_z|':>23} "
        f"{'moving Rest':>12} {'moving Stroke':>14}"
    )
    print(head)
    print("-" * len(head))
    for name, s in scales.items():
        lo, hi = s["head_spine_xy"] / HEAD_SPINE_M[1], s["head_spine_xy"] / HEAD_SPINE_M[0]
        z_lo, z_hi = s["z_range"]
        rest_axes = ",".join(f"{a:.2f}" for a in s["Rest"]["median_abs_v_xyz"])
        print(
            f"{name:<11} {s['head_spine_xy']:>10.2f} {f'{lo:.1f}-{hi:.1f}':>9} "
            f"{f'{z_lo:.1f}-{z_hi:.1f}':>11} "
            f"{s['Rest']['median_speed']:>14.2f} {s['Stroke']['median_speed']:>16.2f} "
            f"{rest_axes:>23} {pct(s['Rest']['moving_share']):>12} "
            f"{pct(s['Stroke']['moving_share']):>14}"
        )
    print(
        "head-spine: median distance in the x-y plane, data units. units/m: that distance over\n"
        f"an adult's {HEAD_SPINE_M[0]}-{HEAD_SPINE_M[1]} m (a rough guess, x-y only). |v|: "
        "median hand speed, data units/s,\nsegmenter's smoothing. moving: share of hand frames "
        f"with some axis |v_k| >= v_min = {opts.v_min} (the\nsegmenter's 'moving' test) during "
        "Rest / Stroke: the default should call Rest still and Stroke moving."
    )
    hs = {name: s["head_spine_xy"] for name, s in scales.items()}
    hs_med = statistics.median(hs.values())
    per_m = hs_med / statistics.mean(HEAD_SPINE_M)
    odd = [n for n, v in hs.items() if not 0.5 < v / hs_med < 2]
    rest_moving = statistics.median(s["Rest"]["moving_share"] for s in scales.values())
    stroke_moving = statistics.median(s["Stroke"]["moving_share"] for s in scales.values())
    print(
        f"READING: x and y are NOT metres. Head-spine is {min(hs.values()):.2f}-"
        f"{max(hs.values()):.2f} data units across files (median {hs_med:.2f}"
        f"),\nso roughly {per_m:.1f} x-y units per metre"
        + (f", and the scale differs between files ({', '.join(odd)} is off by >2x)" if odd else "")
        + ";\nz (1-3) is plausibly depth in metres. The default v_min = "
        f"{opts.v_min} m/s is then ~{opts.v_min / per_m:.2f} m/s in x/y:\nKinect jitter exceeds "
        f"it, the hands count as moving in {pct(rest_moving).strip()} of Rest frames (median over"
        f"\nfiles; {pct(stroke_moving).strip()} in Stroke), so v_min does not separate rest from "
        "motion and rests are\nrarely detected. The data are NOT rescaled here; the alternative "
        "'v_min=0.5, var_min=2.5e-4'\nbelow is about the default's 0.1 m/s and 1e-5 m^2 at "
        f"~{per_m:.0f} units/m (x-y), applied to every file alike\n(z, in metres, then gets "
        "a 5x stricter threshold; b3 a ~10x too lax one).\n"
    )


def print_files(rows: list[dict[str, Any]], summary: dict[str, Any], label: str) -> None:
    print(f"== {label}: breakpoints vs phase changes (union over {', '.join(PARTS)}) ==")
    head = (
        f"{'file':<6} {'sec':>6} {'chg':>4} {'bp':>5} {'bp/chg':>6} | {'hit100':>6} "
        f"{'rand':>6} {'spaced':>6} | {'hit200':>6} {'rand':>6} {'spaced':>6} | "
        f"{'near':>6} {'rand':>6} | {'LH':>4} {'RH':>4} {'LW':>4} {'RW':>4}"
    )
    print(head)
    print("-" * len(head))

    def line(name: str, r: dict[str, Any], f: dict[str, float]) -> None:
        parts = " ".join(f"{r['parts'][p]['breakpoints']:>4}" for p in PARTS)
        print(
            f"{name:<6} {r['seconds']:>6.1f} {r['changes']:>4} {r['union']:>5} "
            f"{r['union'] / max(1, r['changes']):>6.2f} | {pct(f['hit_100ms'])} "
            f"{pct(f['chance_100ms'])} {pct(f['spaced_100ms'])} | {pct(f['hit_200ms'])} "
            f"{pct(f['chance_200ms'])} {pct(f['spaced_200ms'])} | "
            f"{pct(r['bp_near_change_100ms'])} {pct(r['frames_near_change_100ms'])} | {parts}"
        )

    keys = [f"{a}_{b}" for a in ("hit", "chance", "spaced") for b in ("100ms", "200ms")]
    for r in rows:
        line(r["file"].removesuffix("_raw.csv"), r, {k: float(np.mean(r[k])) for k in keys})
    line("ALL", summary, {k: summary[k] for k in keys})
    print(
        "chg: phase changes; bp: union breakpoints (soft+hard, merged within 100 ms); hit100 /\n"
        "hit200: share of phase changes with a union breakpoint within 100 / 200 ms; rand: the\n"
        "same for as many breakpoints on uniformly random frames; spaced: random frames kept no\n"
        "closer than 100 ms, like the union; near: share of union breakpoints within 100 ms of\n"
        "a phase change, and (rand) of all frames; LH..RW: breakpoints per part."
    )
    print("per part over all files (soft+hard; hit = share of phase changes within 100 ms):")
    s = summary
    for p in PARTS:
        q = s["parts"][p]
        print(
            f"  {p:<12} {q['breakpoints']:>6} bp ({q['soft']} soft, {q['hard']} hard), "
            f"{q['breakpoints'] / s['seconds']:.2f}/s; hit {pct(q['hit_100ms'])}, "
            f"rand {pct(q['chance_100ms'])}"
        )
    print()


def print_transitions(summary: dict[str, Any], label: str, min_n: int = 5) -> None:
    print(f"== {label}: by transition, all files pooled (sorted by hit100 - spaced) ==")
    head = (
        f"{'transition':<24} {'n':>4} {'hit100':>6} {'rand':>6} {'spaced':>6} {'lift':>5} "
        f"{'hit200':>6} {'rand':>6} {'spaced':>6}"
    )
    print(head)
    print("-" * len(head))
    items = sorted(
        summary["by_transition"].items(),
        key=lambda kv: -(kv[1]["hit_100ms"] - kv[1]["spaced_100ms"]),
    )
    for name, v in items:
        lift = v["hit_100ms"] / v["spaced_100ms"] if v["spaced_100ms"] else float("nan")
        rare = "" if v["n"] >= min_n else "  (few)"
        print(
            f"{name:<24} {v['n']:>4} {pct(v['hit_100ms'])} {pct(v['chance_100ms'])} "
            f"{pct(v['spaced_100ms'])} {lift:>5.2f} {pct(v['hit_200ms'])} "
            f"{pct(v['chance_200ms'])} {pct(v['spaced_200ms'])}{rare}"
        )
    common = [(n, v) for n, v in items if v["n"] >= min_n]
    if common:
        best, worst = common[0], common[-1]
        print(
            f"lift = hit100 / spaced. Best caught (n >= {min_n}, most above the spaced "
            f"baseline): {best[0]};\nworst: {worst[0]}.\n"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=DATA_DIR)
    parser.add_argument("--json", type=Path, metavar="OUT", help="write the figures here")
    parser.add_argument("--trials", type=int, default=400, help="chance baseline draws")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    files = sorted(args.data.glob("*_raw.csv"))
    if not files:
        raise SystemExit(f"no *_raw.csv files in {args.data}")
    data = [(f, *read_gesture_phase(f)) for f in files]
    default = SETTINGS["default"]
    fr = default.frames(data[0][1].fps)
    print(
        f"{len(files)} files from {args.data}; nominal {data[0][1].fps:g} Hz; parts {PARTS}\n"
        f"default options {asdict(default)}\n"
        f"-> at 30 Hz: h={fr['h']}, rest_frames={fr['rest_frames']}, min_gap={fr['min_gap']}, "
        f"max_gap={fr['max_gap']} frames; rand = mean of {args.trials} seeded draws, "
        f"spaced of {spaced_trials(args.trials)} (seed {args.seed})\n"
    )
    scales = {f.name.removesuffix("_raw.csv"): scale_report(r, ph, default) for f, r, ph in data}
    print_scale(scales, default)
    report: dict[str, Any] = {"parts": PARTS, "scale": scales, "settings": {}}
    for label, opts in SETTINGS.items():
        prep = in_body_frame if "body frame" in label else (lambda r: r)
        rows = [
            evaluate_file(f, prep(r), ph, opts, args.trials, args.seed + i)
            for i, (f, r, ph) in enumerate(data)
        ]
        summary = summarize(rows)
        title = label if label == "default" else f"{label} (ALTERNATIVE global setting)"
        print_files(rows, summary, title)
        if label == "default":
            print_transitions(summary, title)
        report["settings"][label] = {"options": asdict(opts), "files": rows, "overall": summary}
    alt = {k: v["overall"] for k, v in report["settings"].items()}
    print("== summary over all files ==")
    for label, s in alt.items():
        print(
            f"{label:<31} bp/change {s['union'] / s['changes']:5.2f}  hit 100ms "
            f"{pct(s['hit_100ms'])} (rand {pct(s['chance_100ms'])}, spaced "
            f"{pct(s['spaced_100ms'])})  hit 200ms {pct(s['hit_200ms'])} (rand "
            f"{pct(s['chance_200ms'])}, spaced {pct(s['spaced_200ms'])})"
        )
    if args.json:
        args.json.write_text(json.dumps(report, indent=1))
        print(f"\nwrote {args.json}")


if __name__ == "__main__":
    main()
