"""Evaluation on synthetic sessions: train on some performers, test on others.

Run ``python bench/eval_synth.py``. It trains a model with default options on
``streamrec.synth.synthesize_session(seed)`` for the training seeds (default 0-5: six
performers, every exercise, 2-4 repetitions per bout, distractors and sensor noise on) and
evaluates it with :func:`streamrec.evaluation.evaluate_recordings` on the test seeds
(default 100-103: four performers never seen in training), then prints
:func:`streamrec.evaluation.format_report`.

Options: ``--train N`` / ``--test M`` numbers of sessions (seeds ``--train-seed`` ..
``+N-1``, default 0, and ``--test-seed`` .. ``+M-1``, default 100); ``--variant``
``body`` (default: the whole-body spotter), ``parts`` (the paper's per-part CDP with our
vote fusion) or ``parts-sequential`` (the paper's sequential CDP); ``--compare``
evaluates all three on the same model and prints a side-by-side summary; ``--json OUT``
writes the result(s) (with ``--compare``: ``{"body": ..., "parts": ..., ...}``).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from pathlib import Path
from typing import Any

warnings.filterwarnings("ignore", message="nopython is set for njit")

from streamrec.evaluation import evaluate_recordings, format_report  # noqa: E402
from streamrec.synth import synthesize_session  # noqa: E402
from streamrec.train import train  # noqa: E402

#: Recognizer options of each variant.
VARIANTS: dict[str, dict[str, str]] = {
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
    widths = [max(len(row[k]) for row in [head, *rows]) for k in range(len(head))]
    lines = [
        "  ".join(
            c.ljust(w) if i == 0 else c.rjust(w)
            for i, (c, w) in enumerate(zip(row, widths, strict=True))
        )
        for row in [head, *rows]
    ]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def _fmt(value: float | None, fmt: str) -> str:
    return "n/a" if value is None else fmt.format(value)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--train", type=int, default=6, help="training sessions (default 6)")
    ap.add_argument("--test", type=int, default=4, help="test sessions (default 4)")
    ap.add_argument("--train-seed", type=int, default=0, help="first training seed (default 0)")
    ap.add_argument("--test-seed", type=int, default=100, help="first test seed (default 100)")
    ap.add_argument("--variant", choices=VARIANTS, default="body", help="method (default body)")
    ap.add_argument("--compare", action="store_true", help="evaluate every variant")
    ap.add_argument("--json", type=Path, help="write the result(s) as JSON to this file")
    args = ap.parse_args(argv)
    if args.train < 1 or args.test < 1:
        ap.error("--train and --test must be at least 1")
    train_seeds = list(range(args.train_seed, args.train_seed + args.train))
    test_seeds = list(range(args.test_seed, args.test_seed + args.test))
    if set(train_seeds) & set(test_seeds):
        ap.error(f"training and test seeds overlap: {sorted(set(train_seeds) & set(test_seeds))}")

    t0 = time.perf_counter()
    train_takes = [synthesize_session(s) for s in train_seeds]
    test_takes = [synthesize_session(s) for s in test_seeds]
    print(
        f"data: streamrec.synth.synthesize_session(seed), 24 markers at 120 Hz, all exercises, "
        f"distractors and noise on\n"
        f"train: seeds {train_seeds[0]}-{train_seeds[-1]} ({len(train_takes)} performers, "
        f"{sum(len(lab) for _, lab in train_takes)} labelled repetitions, "
        f"{sum(r.duration for r, _ in train_takes):.0f} s)\n"
        f"test:  seeds {test_seeds[0]}-{test_seeds[-1]} ({len(test_takes)} unseen performers, "
        f"{sum(len(lab) for _, lab in test_takes)} labelled repetitions, "
        f"{sum(r.duration for r, _ in test_takes):.0f} s)"
    )
    model = train(train_takes)
    t_train = time.perf_counter() - t0
    print(
        f"model: parts {', '.join(model.parts)}; {len(model.references)} reference patterns "
        f"({model.training.get('references_dropped', 0)} dropped in calibration); "
        f"{len(model.body_references)} body references "
        f"({model.training.get('body_references_dropped', 0)} dropped); "
        f"trained in {t_train:.1f} s\n"
    )
    modes = list(VARIANTS) if args.compare else [args.variant]
    results: dict[str, dict[str, Any]] = {}
    for mode in modes:
        t1 = time.perf_counter()
        results[mode] = evaluate_recordings(model, test_takes, **VARIANTS[mode])
        took = time.perf_counter() - t1
        print(format_report(results[mode], title=f"variant {mode}: evaluated in {took:.1f} s"))
    if args.compare:
        print("The three variants (same model, same test sessions)")
        print(summary_rows(results))
    if args.json:
        payload: Any = results if args.compare else results[modes[0]]
        args.json.write_text(json.dumps(payload, indent=1, allow_nan=False))
        print(f"\nwrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
