"""The paper's tables from evaluation results, as Markdown, CSV and JSON.

- Table II: methods in rows; Mean Trav. / AUROC / AUPRC / Ext.Act.@90R per dataset.
- Table III: wheeled and legged path means under the wheeled and the legged profile.
- Table IV: Path-vs-Rest AUROC, Emb-W and Emb-L per ablation variant.
- Capability: mean ΔT = T_legged − T_wheeled on the (T + 1) / 2 scale per ground-truth
  region, for CAT, its vector-only and prototype-only decompositions and the baselines,
  pooled and per recording (:mod:`catviz.eval.capability`).
- Planned paths: Embodiment AUROC on each profile's planned route to a common goal,
  next to the same on the robots' own routes (:mod:`catviz.eval.paired_paths`).

A :class:`Table` is a header and rows of cells; :func:`write_table` writes
``<name>.md``, ``<name>.csv`` and ``<name>.json`` atomically. Undefined values (no frame
had the metric) print as "–" and are null in JSON.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from catviz.core.atomic import atomic_write_bytes
from catviz.core.provenance import json_safe
from catviz.eval.capability import CAPABILITY_METHODS, REGIONS, capability_ratio
from catviz.eval.evaluate import METHODS, PAIR, DatasetResult
from catviz.scoring.metrics import PATH_METRICS, FrameAverages

METRIC_HEADERS = {
    "mean_trav": "Mean Trav. ↑",
    "auroc": "AUROC ↑",
    "auprc": "AUPRC ↑",
    "ext_act_90r": "Ext.Act.@90R ↓",
}
MAX_BREAKDOWN_ROWS = 8  # per-recording rows in Table III / Embodiment AUROC
T3_COLUMNS = {
    "wheeled_path": "Wheeled Path Mean ↑",
    "legged_path": "Legged Path Mean ↑",
    "legged_only": "Legged-only Mean ↑",
}
EMB_COLUMNS = {
    "emb_w": "Emb-W ↑",
    "emb_l": "Emb-L ↑",
    "emb_mean": "(Emb-W + Emb-L) / 2 ↑",
    "contrast": "Contrast ↑",
}
POOLED = "all"  # the "Frames" cell of the pooled rows


@dataclass
class Table:
    """A titled table: ``rows`` are lists of cells (str for labels, float for values)."""

    name: str
    title: str
    header: list[str]
    rows: list[list[str | float]]
    notes: list[str] = field(default_factory=list)

    def markdown(self) -> str:
        lines = [
            f"**{self.title}**",
            "",
            "| " + " | ".join(self.header) + " |",
            "|" + "|".join("---" for _ in self.header) + "|",
        ]
        lines += ["| " + " | ".join(_fmt(c) for c in row) + " |" for row in self.rows]
        if self.notes:
            lines += [""] + [f"- {n}" for n in self.notes]
        return "\n".join(lines) + "\n"

    def csv(self) -> str:
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(self.header)
        for row in self.rows:
            w.writerow(
                [
                    ""
                    if isinstance(c, float) and math.isnan(c)
                    else (f"{c:.6f}" if isinstance(c, float) else c)
                    for c in row
                ]
            )
        return buf.getvalue()

    def to_json(self) -> dict[str, Any]:
        return json_safe(
            {"title": self.title, "header": self.header, "notes": self.notes, "rows": self.rows}
        )


def _fmt(c: str | float) -> str:
    if isinstance(c, float):
        return "–" if math.isnan(c) else f"{c:.3f}"
    return str(c)


def _get(means: dict[str, float], key: str) -> float:
    return float(means.get(key, math.nan))


def table2(datasets: Sequence[DatasetResult]) -> Table:
    """Table II: each method's four path metrics on each dataset."""
    header = ["Method"] + [f"{d.name}: {METRIC_HEADERS[m]}" for d in datasets for m in PATH_METRICS]
    methods = [m for m in METHODS if any(f"t2/{m}/auroc" in d.averages.values for d in datasets)]
    rows: list[list[str | float]] = []
    for m in methods:
        means = [d.averages.means() for d in datasets]
        rows.append([METHODS[m]] + [_get(mm, f"t2/{m}/{k}") for mm in means for k in PATH_METRICS])
    notes = [
        f"{d.name}: {', '.join(sorted(d.per_run))}; positives = {d.positives}; "
        f"queried profile = {d.queried}; "
        f"{d.frames} frames, {d.averages.counts().get('t2/cat/auroc', 0)} with "
        "positive and exterior pixels"
        for d in datasets
    ]
    return Table("table2", "Table II: traversability prediction", header, rows, notes)


def table3(dataset: DatasetResult) -> Table:
    """Table III: mean (T_p + 1) / 2 over each embodiment's path under each profile."""
    means = dataset.averages.means()
    rows: list[list[str | float]] = [
        [f"{p.capitalize()} profile"] + [_get(means, f"t3/{p}/{c}") for c in T3_COLUMNS]
        for p in PAIR
    ]
    n = dataset.averages.counts().get("t3/wheeled/wheeled_path", 0)
    n_only = dataset.averages.counts().get("t3/wheeled/legged_only", 0)
    w0, w1 = _get(means, "t3/wheeled/wheeled_path"), _get(means, "t3/legged/wheeled_path")
    g0, g1 = _get(means, "t3/wheeled/legged_only"), _get(means, "t3/legged/legged_only")
    notes = [
        f"{dataset.name}: {n} frames with both paths, {n_only} with legged-only pixels",
        f"wheeled -> legged profile: wheeled path {_change(w0, w1)}, "
        f"legged-only pixels {_change(g0, g1)}",
    ]
    for run, avg in _per_run(dataset):
        m = avg.means()
        if "t3/wheeled/wheeled_path" in m:
            notes.append(
                f"frames of {run} only: wheeled path "
                f"{_change(_get(m, 't3/wheeled/wheeled_path'), _get(m, 't3/legged/wheeled_path'))}"
                f", legged-only pixels "
                f"{_change(_get(m, 't3/wheeled/legged_only'), _get(m, 't3/legged/legged_only'))}"
            )
    return Table(
        "table3",
        "Table III: modulation on embodiment-specific paths",
        ["Profile", *T3_COLUMNS.values()],
        rows,
        notes,
    )


def _per_run(dataset: DatasetResult) -> list[tuple[str, FrameAverages]]:
    """The per-recording breakdown for the tables: a few recordings, not a NaviTrace
    folder's hundreds of samples (those stay in metrics.json)."""
    runs = sorted(dataset.per_run.items())
    return runs if len(runs) <= MAX_BREAKDOWN_ROWS else []


def _change(a: float, b: float) -> str:
    if math.isnan(a) or math.isnan(b):
        return "undefined"
    return f"{a:.3f} -> {b:.3f} ({b - a:+.3f}, {100 * (b - a) / a:+.1f} %)"


def embodiment_table(dataset: DatasetResult) -> Table:
    """Embodiment AUROC of each method (the capability signal Table IV measures)."""
    means = dataset.averages.means()
    rows: list[list[str | float]] = [
        [METHODS[m], _get(means, f"emb/{m}/emb_w"), _get(means, f"emb/{m}/emb_l")]
        for m in METHODS
        if f"emb/{m}/emb_w" in dataset.averages.values
    ]
    if len(dataset.per_run) > 1:  # which robot's camera a frame comes from matters
        for run, avg in _per_run(dataset):
            m = avg.means()
            if "emb/cat/emb_w" in m:
                rows.append(
                    [
                        f"CAT, frames of {run} only",
                        _get(m, "emb/cat/emb_w"),
                        _get(m, "emb/cat/emb_l"),
                    ]
                )
    n = dataset.averages.counts().get("emb/cat/emb_l", 0)
    return Table(
        "embodiment",
        "Embodiment AUROC",
        ["Method", "Emb-W ↑", "Emb-L ↑"],
        rows,
        [f"{dataset.name}: {n} frames with exclusive pixels of both paths"],
    )


def capability_table(dataset: DatasetResult) -> Table:
    """ΔT = T_legged − T_wheeled ((T + 1) / 2 scale) per ground-truth region: pooled over
    all frames, then per recording (when there are a few), every method that has it."""
    header = [
        "Frames",
        "Method",
        *(f"ΔT {label}" for label in REGIONS.values()),
        "ΔT legged-only / ΔT shared",
    ]
    scopes = [(POOLED, dataset.averages)]
    if len(dataset.per_run) > 1:
        scopes += _per_run(dataset)
    rows: list[list[str | float]] = []
    for scope, avg in scopes:
        means = avg.means()
        for m, label in CAPABILITY_METHODS.items():
            if f"cap/{m}/shared" in avg.values:
                rows.append(
                    [
                        scope,
                        label,
                        *(_get(means, f"cap/{m}/{r}") for r in REGIONS),
                        capability_ratio(means, m),
                    ]
                )
    counts = dataset.averages.counts()
    means = dataset.averages.means()
    shares = ", ".join(
        f"{label} {100 * _get(means, f'cap/share/{r}'):.1f} %" for r, label in REGIONS.items()
    )
    dist = ", ".join(
        f"{label} {_get(means, f'cap/u_cos_dist/{r}'):.4f}" for r, label in REGIONS.items()
    )
    notes = [
        f"{dataset.name}: {counts.get('cap/cat/shared', 0)} frames with both profiles' "
        f"ground truth, {counts.get('cap/cat/legged_only', 0)} with legged-only pixels",
        "ΔT = (T_legged + 1) / 2 − (T_wheeled + 1) / 2, the mean over a region's pixels "
        "per frame, averaged over frames; the ratio divides the averaged ΔTs",
        "vector only: both maps scored with the wheeled prototype z_w, decoded with "
        "v_legged vs v_wheeled; prototype only: both decoded with v_wheeled, scored "
        "with z_legged vs z_wheeled",
        "constant map: one map for both profiles, so ΔT = 0 by construction",
        f"regions' mean share of the frame: {shares}",
        f"mean 1 − cos(u(v_legged), u(v_wheeled)) per region: {dist}",
    ]
    return Table(
        "capability",
        "Capability: ΔT = T_legged − T_wheeled per ground-truth region",
        header,
        rows,
        notes,
    )


def planned_path_table(dataset: DatasetResult) -> Table:
    """Embodiment AUROC on the paired planned paths next to the same on the robots' own
    routes (one of which is always the camera's)."""
    header = [
        "Method",
        *(f"{h} (own routes)" for h in EMB_COLUMNS.values()),
        *(f"{h} (planned)" for h in EMB_COLUMNS.values()),
    ]
    means = dataset.averages.means()

    def row(label: str, m: str, mm: dict[str, float]) -> list[str | float]:
        return [
            label,
            *(_get(mm, f"emb/{m}/{k}") for k in EMB_COLUMNS),
            *(_get(mm, f"pp/{m}/{k}") for k in EMB_COLUMNS),
        ]

    rows = [
        row(label, m, means)
        for m, label in CAPABILITY_METHODS.items()
        if f"pp/{m}/emb_w" in dataset.averages.values
    ]
    if len(dataset.per_run) > 1:
        for run, avg in _per_run(dataset):
            mm = avg.means()
            for m in ("cat", "constant_map"):
                if f"pp/{m}/emb_w" in avg.values:
                    rows.append(row(f"{CAPABILITY_METHODS[m]}, frames of {run} only", m, mm))
    counts = dataset.averages.counts()
    planned = counts.get("pp/exclusive_share/legged", 0)
    skipped = (
        "; ".join(
            f"{n} {reason.removeprefix('planned paths: ')}"
            for reason, n in sorted(dataset.skipped_frames.items())
            if reason.startswith("planned paths: ")
        )
        or "none"
    )
    notes = [
        f"{dataset.name}: {planned} frames with planned paths, "
        f"{counts.get('pp/cat/emb_w', 0)} of them with exclusive pixels of both; "
        f"{counts.get('emb/cat/emb_w', 0)} frames with both own routes",
        f"frames without planned paths: {skipped}",
        "planned: each profile's shortest route on its own ground-truth mask from the "
        "bottom centre to one goal ahead reachable by both, drawn with one footprint "
        "width and clipped to the profile's mask (catviz/eval/paired_paths.py); "
        "own routes: the frame's robot's future path and the other robot's route",
        "contrast: the AUROC with which T_legged − T_wheeled ranks the legged path's "
        "exclusive pixels above the wheeled path's; it and (Emb-W + Emb-L) / 2 are "
        "exactly 0.5 for any map that is the same for both profiles (the constant "
        "map), wherever its values lie",
        "share of a planned path's pixels not on the other: wheeled "
        f"{100 * _get(means, 'pp/exclusive_share/wheeled'):.1f} %, legged "
        f"{100 * _get(means, 'pp/exclusive_share/legged'):.1f} %",
    ]
    return Table("planned_paths", "Embodiment AUROC on paired planned paths", header, rows, notes)


def has_ground_truth_metrics(dataset: DatasetResult) -> bool:
    """Whether any frame gave capability values (catworld ground truth)."""
    return "cap/cat/shared" in dataset.averages.values


def table4(variants: Sequence[tuple[str, DatasetResult]], notes: Sequence[str] = ()) -> Table:
    """Table IV: one row per (label, result of that variant's checkpoint)."""
    rows: list[list[str | float]] = []
    for label, res in variants:
        m = res.averages.means()
        rows.append(
            [label, _get(m, "t2/cat/auroc"), _get(m, "emb/cat/emb_w"), _get(m, "emb/cat/emb_l")]
        )
    return Table(
        "table4",
        "Table IV: ablation of the capability conditioning",
        ["Variant", "AUROC ↑", "Emb-W ↑", "Emb-L ↑"],
        rows,
        list(notes),
    )


def write_table(table: Table, out: Path) -> list[Path]:
    """``<out>/<name>.md|.csv|.json``, each written atomically; returns the paths."""
    paths = [out / f"{table.name}.{ext}" for ext in ("md", "csv", "json")]
    texts = [table.markdown(), table.csv(), json.dumps(table.to_json(), indent=2) + "\n"]
    for p, t in zip(paths, texts, strict=True):
        atomic_write_bytes(p, t.encode())
    return paths


def write_json(data: Any, path: Path) -> None:
    """Strict JSON (NaN -> null), atomically."""
    atomic_write_bytes(path, (json.dumps(json_safe(data), indent=2) + "\n").encode())
