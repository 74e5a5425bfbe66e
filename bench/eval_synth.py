"""Evaluation on synthetic sessions: train on some performers, test on others.

Run ``python bench/eval_synth.py``. It trains a model with default options on
``streamrec.synth.synthesize_session(seed)`` for the training seeds (default 0-5: six
performers, every exercise, 2-4 repetitions per bout, distractors and sensor noise on) and
evaluates it with :func:`streamrec.evaluation.report.evaluate_recordings` on the test seeds
(default 100-103: four performers never seen in training), then prints
:func:`streamrec.evaluation.report.format_report`.

Options: ``--train N`` / ``--test M`` numbers of sessions (seeds ``--train-seed`` ..
``+N-1``, default 0, and ``--test-seed`` .. ``+M-1``, default 100); ``--variant``
``body`` (default: the whole-body spotter), ``parts`` (the paper's per-part CDP with our
vote fusion) or ``parts-sequential`` (the paper's sequential CDP); ``--compare``
evaluates all three on the same model and prints a side-by-side summary; ``--json OUT``
writes the result(s) (with ``--compare``: ``{"body": ..., "parts": ..., ...}``).

``--splits K`` repeats the evaluation on K disjoint splits of performers (split ``i``
trains on seeds ``train-seed + 10 i ..`` and tests on ``test-seed + 100 i ..``) and
prints one summary row per split and variant plus the mean, so that a figure can be told
from the luck of one split. ``--body KEY=VALUE`` (repeatable) overrides an option of the
whole-body spotter's training (``streamrec.model_options.BODY_DEFAULTS``), e.g.
``--body snap_s=0`` for detections left on the step grid.

``--capture-stage`` measures what a capture stage gives instead: one performer performs
each exercise 3 times in a take of its own (17 takes), a model of ``--variant``'s method
is trained on those takes alone, and it spots two full sessions of another performer;
four such pairs (performers 1000, 1010, 1020, 1030 -> 500-501, 510-511, ...), each row
and the mean.

``--small-vocabulary`` measures a capture stage with few motions, as a game or an
installation has: one session of one performer doing K exercises (2, 4, 8 and 12, drawn
at random) 3 times each (``--reps``) with its rests, moves between exercises and
distractors, trains a model of ``--variant``'s method on it, and spots a session of the
same exercises by another performer; three draws per K (seeds 0, 2, 4 -> 1, 3, 5), event
precision / recall / F1 over them.

``--no-rest`` measures performances with no pause: the model of the default split
(performers 0-5, taught from sessions with rests) on its four unseen performers' sessions
(100-103) twice, as generated and with ``rests=False`` (the same movements, but no rest
between bouts and distractors and no pause between repetitions, from the take's first
rest to its last), event P / R / F1 and decision latency p50 / p90 (the
event's decision after the motion's true end), beside the DTW template baseline of
``bench/eval_real.py`` on the same streams (issue 27: F1 >= 0.75, p50 <= 0.5 s and p90
<= 1.0 s with no pause).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np

warnings.filterwarnings("ignore", message="nopython is set for njit")

from streamrec.commands.options import parse_body_option  # noqa: E402
from streamrec.errors import ConfigError  # noqa: E402
from streamrec.evaluation.conventions import prf  # noqa: E402
from streamrec.evaluation.report import evaluate_recordings, format_report  # noqa: E402
from streamrec.model_options import BodyMethodOptions  # noqa: E402
from streamrec.synth import EXERCISES, synthesize_session, synthesize_session_full  # noqa: E402
from streamrec.training.trainer import TrainOptions, train  # noqa: E402

#: Recognizer options of each variant.
VARIANTS: dict[str, dict[str, str]] = {
    "pose": {"method": "pose"},
    "body": {"method": "body"},
    "parts": {"method": "parts", "mode": "spotting"},
    "parts-sequential": {"method": "parts", "mode": "sequential"},
}


def summary_rows(results: dict[str, dict[str, Any]]) -> str:
    keys = [
        ("event_precision", "event precision", "{:.3f}"),
        ("event_recall", "event recall", "{:.3f}"),
        ("event_f1", "event F1", "{:.3f}"),
        ("boundary_error_s", "boundary error (s)", "{:.3f}"),
        ("latency_s", "latency (s)", "{:.3f}"),
    ]
    head = ["measure", *results]
    rows: list[list[str]] = []
    for key, name, fmt in keys:
        rows.append([name, *(_fmt(r[key], fmt) for r in results.values())])
    for which, name in ((None, "segment accuracy"), ("labelled", "  labelled segments only")):
        row = [name]
        for r in results.values():
            seg = r["segment_accuracy"] if which is None else r["segment_accuracy"][which]
            row.append(_fmt(seg["overall"], "{:.1%}"))
        rows.append(row)
    parts = next(iter(results.values()))["segment_accuracy"]["per_part"]
    for p in parts:
        rows.append(
            [
                f"  {p}",
                *(_fmt(r["segment_accuracy"]["per_part"][p], "{:.1%}") for r in results.values()),
            ]
        )
    return _table(head, rows, left=1)


def _table(head: list[str], rows: list[list[str]], left: int) -> str:
    """Text table: the first ``left`` columns left-aligned, the others right-aligned."""
    widths = [max(len(row[k]) for row in [head, *rows]) for k in range(len(head))]
    lines = [
        "  ".join(
            c.ljust(w) if i < left else c.rjust(w)
            for i, (c, w) in enumerate(zip(row, widths, strict=True))
        )
        for row in [head, *rows]
    ]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def _fmt(value: float | None, fmt: str) -> str:
    return "n/a" if value is None else fmt.format(value)


SPLIT_KEYS = (
    ("event_f1", "F1", "{:.3f}"),
    ("event_precision", "P", "{:.3f}"),
    ("event_recall", "R", "{:.3f}"),
    ("boundary_error_s", "boundary (s)", "{:.3f}"),
    ("latency_s", "latency (s)", "{:.2f}"),
)


def split_rows(rows: list[tuple[str, str, dict[str, Any]]]) -> str:
    """One line per (split, variant) and the mean per variant."""
    head = ["split", "variant", *(name for _, name, _ in SPLIT_KEYS), "seg acc"]

    def cells(r: dict[str, Any]) -> list[str]:
        return [
            *(_fmt(r[k], fmt) for k, _, fmt in SPLIT_KEYS),
            _fmt(r["segment_accuracy"]["overall"], "{:.1%}"),
        ]

    table = [[split, variant, *cells(r)] for split, variant, r in rows]
    for variant in dict.fromkeys(v for _, v, _ in rows):
        rs = [r for _, v, r in rows if v == variant]
        mean: dict[str, Any] = {
            k: sum(r[k] for r in rs) / len(rs) if all(r[k] is not None for r in rs) else None
            for k, _, _ in SPLIT_KEYS
        }
        seg = [r["segment_accuracy"]["overall"] for r in rs]
        mean["segment_accuracy"] = {"overall": sum(seg) / len(seg) if None not in seg else None}
        table.append(["mean", variant, *cells(mean)])
    return _table(head, table, left=2)


def _body_options(pairs: list[str], ap: argparse.ArgumentParser) -> BodyMethodOptions:
    try:
        return BodyMethodOptions(**dict(parse_body_option(pair) for pair in pairs))
    except ConfigError as exc:
        ap.error(f"--body: {exc}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--train", type=int, default=6, help="training sessions (default 6)")
    ap.add_argument("--test", type=int, default=4, help="test sessions (default 4)")
    ap.add_argument("--train-seed", type=int, default=0, help="first training seed (default 0)")
    ap.add_argument("--test-seed", type=int, default=100, help="first test seed (default 100)")
    ap.add_argument("--variant", choices=VARIANTS, default="body", help="method (default body)")
    ap.add_argument("--compare", action="store_true", help="evaluate every variant")
    ap.add_argument("--splits", type=int, default=1, help="disjoint performer splits (default 1)")
    ap.add_argument("--body", action="append", default=[], metavar="KEY=VALUE",
                    help="override a body-spotter training option (repeatable)")  # fmt: skip
    ap.add_argument("--json", type=Path, help="write the result(s) as JSON to this file")
    ap.add_argument(
        "--capture-stage", action="store_true", help="one performer's takes -> another performer"
    )
    ap.add_argument(
        "--small-vocabulary", action="store_true",
        help="one take of 2-12 motions by one performer -> another performer",
    )  # fmt: skip
    ap.add_argument("--reps", type=int, default=3, help="--small-vocabulary repetitions (3)")
    ap.add_argument(
        "--no-rest", action="store_true",
        help="the default split's unseen performers with rests and with none",
    )  # fmt: skip
    args = ap.parse_args(argv)
    if args.small_vocabulary and args.reps < 1:
        ap.error("--reps must be at least 1")
    one = (
        (args.no_rest, lambda: no_rest(args.variant)),
        (args.small_vocabulary, lambda: small_vocabulary(args.variant, args.reps)),
        (args.capture_stage, lambda: capture_stage(args.variant)),
    )
    for wanted, run in one:  # (a measurement of its own: its result, then done)
        if wanted:
            result = run()
            if args.json:
                args.json.write_text(json.dumps(result, indent=1, allow_nan=False))
                print(f"\nwrote {args.json}")
            return 0
    if args.train < 1 or args.test < 1 or args.splits < 1:
        ap.error("--train, --test and --splits must be at least 1")
    if args.train > 10 and args.splits > 1:
        ap.error("with --splits, --train must be at most 10 (splits are 10 seeds apart)")
    if args.test > 100 and args.splits > 1:
        ap.error("with --splits, --test must be at most 100 (splits are 100 seeds apart)")
    options = TrainOptions(method="body", body=_body_options(args.body, ap),
                           methods=("pose", "body", "parts"))  # fmt: skip
    modes = list(VARIANTS) if args.compare else [args.variant]
    split_results: list[tuple[str, str, dict[str, Any]]] = []
    payload: dict[str, Any] = {}
    for split in range(args.splits):
        results = evaluate_split(args, options, modes, split, verbose=args.splits == 1)
        seeds = (args.train_seed + 10 * split, args.test_seed + 100 * split)
        label = f"{split}: train {seeds[0]}.., test {seeds[1]}.."
        split_results.extend((label, mode, r) for mode, r in results.items())
        payload[str(split)] = results
    if args.splits > 1:
        print("\nPer split (disjoint performers; the same options everywhere)")
        print(split_rows(split_results))
    if args.json:
        out: Any = payload if args.splits > 1 else payload["0"]
        if args.splits == 1 and not args.compare:
            out = out[modes[0]]
        args.json.write_text(json.dumps(out, indent=1, allow_nan=False))
        print(f"\nwrote {args.json}")
    return 0


def evaluate_split(
    args: argparse.Namespace, options: TrainOptions, modes: list[str], split: int, verbose: bool
) -> dict[str, dict[str, Any]]:
    """Train on the split's performers, evaluate ``modes`` on its unseen ones."""
    first_train = args.train_seed + 10 * split
    first_test = args.test_seed + 100 * split
    train_seeds = list(range(first_train, first_train + args.train))
    test_seeds = list(range(first_test, first_test + args.test))
    if set(train_seeds) & set(test_seeds):
        raise SystemExit(
            f"training and test seeds overlap: {sorted(set(train_seeds) & set(test_seeds))}"
        )
    t0 = time.perf_counter()
    train_takes = [synthesize_session(s) for s in train_seeds]
    test_takes = [synthesize_session(s) for s in test_seeds]
    print(
        f"split {split}: data: streamrec.synth.synthesize_session(seed), 24 markers at 120 Hz, "
        f"all exercises, distractors and noise on\n"
        f"train: seeds {train_seeds[0]}-{train_seeds[-1]} ({len(train_takes)} performers, "
        f"{sum(len(lab) for _, lab in train_takes)} labelled repetitions, "
        f"{sum(r.duration for r, _ in train_takes):.0f} s)\n"
        f"test:  seeds {test_seeds[0]}-{test_seeds[-1]} ({len(test_takes)} unseen performers, "
        f"{sum(len(lab) for _, lab in test_takes)} labelled repetitions, "
        f"{sum(r.duration for r, _ in test_takes):.0f} s)"
    )
    model = train(train_takes, options)
    t_train = time.perf_counter() - t0
    print(
        f"model: parts {', '.join(model.parts)}; "
        f"{len(model.per_part.references)} reference patterns "
        f"({model.training.get('references_dropped', 0)} dropped in calibration); "
        f"{len(model.body.references)} body references "
        f"({model.training.get('body_references_dropped', 0)} dropped); "
        f"trained in {t_train:.1f} s\n"
    )
    results: dict[str, dict[str, Any]] = {}
    for mode in modes:
        t1 = time.perf_counter()
        results[mode] = evaluate_recordings(model, test_takes, **VARIANTS[mode])
        took = time.perf_counter() - t1
        if verbose:
            print(format_report(results[mode], title=f"variant {mode}: evaluated in {took:.1f} s"))
    if verbose and len(modes) > 1:
        print("The three variants (same model, same test sessions)")
        print(summary_rows(results))
    return results


def capture_stage(variant: str, pairs: int = 4) -> dict[str, Any]:
    """``--capture-stage`` (module docstring): per pair, the trained performer's take
    count and the unseen performer's event P / R / F1."""
    options = TrainOptions(methods=(VARIANTS[variant]["method"],))
    names = list(EXERCISES)
    rows: dict[str, Any] = {}
    print(f"capture stage: one performer, one take of 3 repetitions per exercise ({len(names)} "
          f"takes) -> two sessions of another performer; variant {variant}")  # fmt: skip
    for i in range(pairs):
        seed = 1000 + 10 * i
        who = synthesize_session_full(seed, exercises=names[:1]).performer
        takes = [synthesize_session(seed + n, exercises=[e], reps=(3, 3), performer=who)
                 for n, e in enumerate(names)]  # fmt: skip
        model = train(takes, options)
        tests = [synthesize_session(s) for s in (500 + 10 * i, 501 + 10 * i)]
        r = evaluate_recordings(model, tests, **VARIANTS[variant])
        rows[str(seed)] = r
        print(f"  performer {seed} -> {500 + 10 * i}-{501 + 10 * i}: F1 {r['event_f1']:.3f}  "
              f"P {r['event_precision']:.3f}  R {r['event_recall']:.3f}  latency "
              f"{_fmt(r['latency_s'], '{:.2f}')} s")  # fmt: skip
    mean = float(np.mean([r["event_f1"] for r in rows.values()]))
    print(f"  mean F1 {mean:.3f}")
    return {"pairs": rows, "mean_f1": mean}


def small_vocabulary(
    variant: str, reps: int, sizes: tuple[int, ...] = (2, 4, 8, 12)
) -> dict[str, Any]:
    """``--small-vocabulary`` (module docstring): per vocabulary size, event P / R / F1
    over three draws of exercises and performers."""
    options = TrainOptions(methods=(VARIANTS[variant]["method"],))
    names = list(EXERCISES)
    rows: dict[str, Any] = {}
    print(f"small vocabulary: one session of K exercises x {reps} repetitions by one performer "
          f"-> a session of another; variant {variant}")  # fmt: skip
    for k in sizes:
        matched = detected = labelled = 0
        for seed in (0, 2, 4):
            chosen = [names[i] for i in np.random.default_rng(seed).permutation(len(names))[:k]]
            take, test = (synthesize_session(s, exercises=chosen, reps=(reps, reps))
                          for s in (seed, seed + 1))  # fmt: skip
            r = evaluate_recordings(train([take], options), [test], **VARIANTS[variant])
            row = r["per_recording"][0]
            matched += row["n_matched"]
            detected += row["n_detections"]
            labelled += row["n_labels"]
        p, rec, f1 = prf(matched, detected, labelled)
        rows[str(k)] = {"precision": p, "recall": rec, "f1": f1, "motions": labelled}
        print(f"  {k:2d} exercises: P {p:.3f}  R {rec:.3f}  F1 {f1:.3f}  ({labelled} motions)")
    mean = float(np.mean([r["f1"] for r in rows.values()]))
    print(f"  mean F1 {mean:.3f}")
    return {"sizes": rows, "mean_f1": mean}


def no_rest(
    variant: str, train_seeds: range = range(6), test_seeds: range = range(100, 104)
) -> dict[str, Any]:
    """``--no-rest`` (module docstring): per kind of stream, the method's and the
    baseline's event P / R / F1 and latency over the unseen performers' sessions."""
    from dtw_baseline import DtwBaseline
    from eval_real import spot_streams

    method = VARIANTS[variant]["method"]
    if set(VARIANTS[variant]) != {"method"}:
        raise SystemExit(f"--no-rest takes a method's default variant, not {variant!r}")
    takes = [synthesize_session(s) for s in train_seeds]
    model = train(takes, TrainOptions(methods=(method,)))
    base = DtwBaseline().fit(takes)
    rows: dict[str, Any] = {}
    print(f"no rest: trained on performers {train_seeds[0]}-{train_seeds[-1]} (sessions with "
          f"rests), spotting performers {test_seeds[0]}-{test_seeds[-1]}; "
          f"variant {variant}")  # fmt: skip
    print(f"  {'streams':26s} {'P / R / F1':>18s}   latency p50 / p90   baseline P / R / F1")
    for kind, rests in (("as generated (with rests)", True), ("no rest, no pause", False)):
        streams = [synthesize_session(s, rests=rests) for s in test_seeds]
        spot = spot_streams(model, base, streams, [method])
        seconds = sum(rec.duration for rec, _ in streams)
        rows[kind] = {**spot, "seconds": seconds}
        m, b = spot[method], spot["dtw baseline"]
        print(f"  {kind:26s} {m['precision']:.2f} / {m['recall']:.2f} / {m['f1']:.2f}   "
              f"{m['latency']:>17s}   {b['precision']:.2f} / {b['recall']:.2f} / {b['f1']:.2f}"
              f"  ({m['truths']} motions in {seconds:.0f} s)")  # fmt: skip
    return rows


if __name__ == "__main__":
    sys.exit(main())
