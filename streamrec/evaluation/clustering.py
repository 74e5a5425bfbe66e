"""The paper's Table 1 (the clustering of the training segments), both ways it is built.

- :func:`clustering_table` -- from counts given per part: segments, clusters and the
  misclassified segments (a human judgement), with the rates;
- :func:`table1` -- from a model's training record (``model.training["table1"]``):
  segments, clusters and reference patterns kept; misclassified is not measured
  (``None``). This is the ``table1`` of :func:`~streamrec.evaluation.runs.evaluate_events`.

The two are different tables (different columns, and :func:`clustering_table` checks its
counts while :func:`table1` reports what the training recorded), so neither is built from
the other.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

from streamrec.errors import ConfigError

if TYPE_CHECKING:
    from streamrec.model import Model


# -- clustering (Table 1) ---------------------------------------------------------------------


def clustering_table(
    parts: Sequence[str],
    n_segments: Mapping[str, int] | Sequence[int],
    n_clusters: Mapping[str, int] | Sequence[int],
    n_misclassified: Mapping[str, int] | Sequence[int],
) -> dict[str, Any]:
    """The paper's Table 1: per body part, segments, clusters and misclassified segments.

    Each count is a mapping ``part -> count`` or a sequence aligned with ``parts``.
    Per part (and in ``total``, the sums over parts) the result holds ``segments``,
    ``clusters``, ``misclassified``, ``misclassified_rate`` = misclassified / segments and
    ``segments_per_cluster`` = segments / clusters (``None`` when the denominator is 0).
    """
    names = [str(p) for p in parts]
    if len(set(names)) != len(names):
        raise ConfigError(f"clustering_table parts must be distinct, got {names}")
    cols = {
        "segments": _aligned("n_segments", names, n_segments),
        "clusters": _aligned("n_clusters", names, n_clusters),
        "misclassified": _aligned("n_misclassified", names, n_misclassified),
    }
    per_part: dict[str, dict[str, Any]] = {}
    for i, p in enumerate(names):
        s, c, m = (cols[k][i] for k in ("segments", "clusters", "misclassified"))
        if c > s or m > s:
            raise ConfigError(
                f"part {p!r}: {c} clusters and {m} misclassified segments cannot exceed its "
                f"{s} segments"
            )
        per_part[p] = _cluster_row(s, c, m)
    total = _cluster_row(*(sum(cols[k]) for k in ("segments", "clusters", "misclassified")))
    return {"per_part": per_part, "total": total}


def _cluster_row(s: int, c: int, m: int) -> dict[str, Any]:
    return {
        "segments": s,
        "clusters": c,
        "misclassified": m,
        "misclassified_rate": m / s if s else None,
        "segments_per_cluster": s / c if c else None,
    }


def _aligned(name: str, parts: list[str], counts: Mapping[str, int] | Sequence[int]) -> list[int]:
    if isinstance(counts, Mapping):
        missing = [p for p in parts if p not in counts]
        if missing:
            raise ConfigError(f"clustering_table {name} has no count for parts {missing}")
        values = [counts[p] for p in parts]
    else:
        values = list(counts)
        if len(values) != len(parts):
            raise ConfigError(
                f"clustering_table {name} has {len(values)} counts for {len(parts)} parts"
            )
    for p, v in zip(parts, values, strict=True):
        if isinstance(v, bool) or not isinstance(v, int) or v < 0:
            raise ConfigError(f"clustering_table {name} of {p!r} must be an int >= 0, got {v!r}")
    return values


# -- Table 1 from a model's training --------------------------------------------------------


def table1(model: Model) -> dict[str, Any]:
    """The paper's Table 1 from ``model.training["table1"]``: per part and ``total``,
    ``segments`` (training segments), ``clusters``, ``references``,
    ``segments_per_cluster`` and ``misclassified`` (not measured: ``None``)."""
    raw = model.training.get("table1", {}) if isinstance(model.training, dict) else {}
    per_part: dict[str, dict[str, Any]] = {}
    for part in model.parts:
        row = raw.get(part, {})
        segs = int(row.get("segments", 0))
        clusters = int(row.get("clusters", model.codebooks[part].n_clusters))
        own = sum(1 for r in model.per_part.references if r.part == part)
        refs = int(row.get("references", own))
        per_part[part] = _table1_row(segs, clusters, refs)
    total = _table1_row(
        sum(r["segments"] for r in per_part.values()),
        sum(r["clusters"] for r in per_part.values()),
        sum(r["references"] for r in per_part.values()),
    )
    return {"per_part": per_part, "total": total}


def _table1_row(segments: int, clusters: int, references: int) -> dict[str, Any]:
    return {
        "segments": segments,
        "clusters": clusters,
        "references": references,
        "segments_per_cluster": segments / clusters if clusters else None,
        "misclassified": None,
    }
