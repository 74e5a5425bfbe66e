"""Training on the examples a live run recorded (``streamrec run --teach DIR``): the job
the run's :class:`~streamrec.live.teaching.Teacher` runs in a process of its own."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from streamrec.errors import ConfigError
from streamrec.formats import read_labels, read_recording, sidecar_path

__all__ = ["train_examples"]


def train_examples(directory: str, method: str, out: str) -> dict[str, Any]:
    """Train on every take in ``directory`` (each ``.npz`` with its ``.labels.csv``) with
    ``method``; the model written to ``out``. Runs in the teacher's training process."""
    from streamrec.training.trainer import TrainOptions, train

    takes = []
    for path in sorted(Path(directory).glob("*.npz")):
        if path.name == Path(out).name or not sidecar_path(path).exists():
            continue
        takes.append((read_recording(path), read_labels(sidecar_path(path))))
    if not any(labels for _, labels in takes):
        raise ConfigError(f"no labelled example in {directory} yet: record some first")
    started = time.perf_counter()
    # (the running model's method: recognized the same way)
    model = train(takes, TrainOptions(method=method))
    model.save(out)
    labels = sorted({lab.label for _, labels in takes for lab in labels})
    return {"takes": len(takes), "labels": labels, "seconds": time.perf_counter() - started}
