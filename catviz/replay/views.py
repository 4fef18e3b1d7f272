"""What replay draws beside the stream, each optional: the model (``--checkpoint``), a
labels folder (``--labels``), per-frame path metrics (``--metrics``) and each profile's
plan (``--plan``)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import rerun as rr

from catviz.core.assets import DEFAULT_CHECKPOINT, trained_checkpoint
from catviz.core.errors import CatvizError
from catviz.core.topics import gt_traversable_topic
from catviz.eval.defaults import MIN_AUROC
from catviz.profiles import ProfileSet, RobotProfile
from catviz.scoring.metrics import FrameAverages
from catviz.viz.log import ScalarColumns, log_labels, log_scalar, rgb_archetype
from catviz.viz.paths import LOG, path_metric


@dataclass
class ModelOptions:
    """Replay through the CAT model: a checkpoint folder and the profiles to score (None:
    every profile of the checkpoint)."""

    checkpoint: Path
    profiles: list[str] | None
    encoder: str | None = None  # override the checkpoint's encoder id or folder
    segmenter: str | None = None  # override the checkpoint's segmenter id or folder
    dtype: str = "fp32"
    # A profiles file whose vectors replace the checkpoint's for the profiles it names
    # (e.g. from ``catviz profiles derive``), and whose footprints the views use.
    profiles_file: Path | None = None


def replay_checkpoint(
    checkpoint: Path | None,
    no_model: bool,
    model_flags: list[str],
    shipped: Path = DEFAULT_CHECKPOINT,
) -> tuple[Path | None, str | None]:
    """The checkpoint replay runs and a note for the user: ``--checkpoint``, else the
    ``shipped`` one; None with ``--no-model``, or (with a note) when the shipped one is
    missing or untrained and no flag needs the model. ``model_flags``: the model's
    flags given (``--checkpoint``, ``--profiles``, ``--metrics``, ...)."""
    if no_model:
        if model_flags:
            raise CatvizError(
                f"--no-model replays without the model: drop {', '.join(model_flags)}"
            )
        return None, None
    if checkpoint is not None:
        return checkpoint, None
    trained = trained_checkpoint(shipped)
    if trained is not None:
        return trained, None
    if model_flags:
        raise CatvizError(
            f"{model_flags[0]} needs a model: the shipped {shipped} is missing or "
            "not trained; pass --checkpoint FOLDER"
        )
    note = (
        f"the shipped {shipped} is missing or not trained; replaying without "
        "the model (--checkpoint FOLDER runs one)"
    )
    return None, note


def load_model(options: ModelOptions, known: ProfileSet, fallback: RobotProfile):
    """The CATRunner (``known``'s vectors in it when the user named their file) and the
    RobotProfile (footprint) of each requested profile."""
    from catviz.cat.inference import CATRunner

    runner = CATRunner.from_checkpoint(
        options.checkpoint,
        encoder=options.encoder,
        segmenter=options.segmenter,
        dtype=options.dtype,
        profiles=known,
        note=print,
    )
    names = list(runner.profiles) if options.profiles is None else options.profiles
    unknown = [p for p in names if p not in runner.profiles]
    if unknown:
        raise CatvizError(
            f"--profiles {','.join(unknown)}: not in checkpoint {options.checkpoint} "
            f"(it has {', '.join(runner.profiles)})"
        )
    return runner, [known.get(name, fallback) for name in names]


@dataclass
class LabelsView:
    """A labels folder shown beside the replay (``--labels``)."""

    by_stamp: dict  # stamp_ns → catviz.labels.storage.FrameLabels
    profile: str  # the profile the labels were made for (its GT mask is shown)
    min_confidence: float
    min_iou: float

    @classmethod
    def load(cls, folder: Path) -> LabelsView:
        from catviz.labels.storage import load_labels, load_manifest

        manifest = load_manifest(folder)
        thresholds = manifest.get("thresholds", {})
        return cls(
            load_labels(folder),
            str(manifest.get("profile", "wheeled")),
            float(thresholds.get("min_confidence", 0.0)),
            float(thresholds.get("min_iou", 0.0)),
        )

    def log(self, rec: rr.RecordingStream, result, jpeg_quality: int) -> None:
        frame = result.frame
        gt = frame.ground_truth.get(gt_traversable_topic(self.profile))
        log_labels(
            rec,
            frame,
            rgb_archetype(frame, jpeg_quality),
            self.by_stamp.get(frame.stamp_ns),
            result.trajectory,
            None if gt is None else gt > 0,
            self.min_confidence,
            self.min_iou,
        )


@dataclass
class MetricsView:
    """``--metrics``: per frame and model profile, the Path-vs-Rest metrics of the
    profile's traversability map against that profile's safety-buffered future path
    (the recording's own trajectory with the profile's footprint), as time series; a
    frame whose AUROC is below ``min_auroc`` is a warning in the log.

    Computed in the model's square frame, as ``catviz eval`` does.
    """

    min_auroc: float = MIN_AUROC
    values: dict[str, FrameAverages] = field(default_factory=dict)  # profile -> averages
    low: dict[str, int] = field(default_factory=dict)  # profile -> frames below min_auroc

    def log(self, rec: rr.RecordingStream, result, columns: ScalarColumns | None = None) -> None:
        from catviz.scoring.metrics import path_metrics
        from catviz.scoring.positives import to_square

        maps = result.maps
        if maps is None:
            return
        for name, t in maps.traversability.items():
            traj = result.profile_trajectories.get(name)
            avg = self.values.setdefault(name, FrameAverages())
            if traj is None or not traj.buffered.any():
                avg.add(f"{name}/auroc", float("nan"))
                continue
            m = path_metrics(t, to_square(traj.buffered, t.shape[0]))
            avg.add_all(name, m)
            for key, value in m.items():
                if np.isfinite(value):
                    log_scalar(rec, path_metric(name, key), result.frame, value, columns)
            if m["auroc"] < self.min_auroc:
                self.low[name] = self.low.get(name, 0) + 1
                rec.log(
                    LOG,
                    rr.TextLog(
                        f"frame {result.frame.number} ({result.frame.stamp_s:.2f} s): {name} "
                        f"AUROC {m['auroc']:.2f} < {self.min_auroc:.2f}",
                        level=rr.TextLogLevel.WARN,
                    ),
                )

    def summary(self) -> list[tuple[str, str]]:
        """(label, value) rows for the replay summary."""
        rows = []
        for name, avg in self.values.items():
            means, counts = avg.means(), avg.counts()
            rows.append(
                (
                    f"{name}: mean AUROC / AUPRC / Ext.Act.@90R",
                    f"{means.get(f'{name}/auroc', float('nan')):.3f} / "
                    f"{means.get(f'{name}/auprc', float('nan')):.3f} / "
                    f"{means.get(f'{name}/ext_act_90r', float('nan')):.3f} over "
                    f"{counts.get(f'{name}/auroc', 0)} frames "
                    f"({avg.skipped.get(f'{name}/auroc', 0)} without a path)",
                )
            )
            rows.append(
                (f"{name}: frames with AUROC < {self.min_auroc:.2f}", str(self.low.get(name, 0)))
            )
        return rows


@dataclass
class PlanView:
    """``--plan``: per frame and model profile, the greedy pure-pursuit plan on the
    profile's map (:mod:`catviz.planner`), drawn over its view and in 3D, with its health
    series; a frame whose arc crosses ground the map masks is a warning in the log."""

    planned: dict[str, int] = field(default_factory=dict)  # profile -> frames with a target
    no_target: dict[str, int] = field(default_factory=dict)  # profile -> frames without
    crossing: dict[str, int] = field(default_factory=dict)  # profile -> arcs over a hazard
    shares: dict[str, list[float]] = field(default_factory=dict)  # profile -> hazard shares

    def log(self, rec: rr.RecordingStream, result) -> None:
        frame = result.frame
        for name, plan in result.plans.items():
            if plan.target_base is None:
                self.no_target[name] = self.no_target.get(name, 0) + 1
                continue
            self.planned[name] = self.planned.get(name, 0) + 1
            self.shares.setdefault(name, []).append(plan.hazard_share)
            if plan.hazard_length_m > 0:
                self.crossing[name] = self.crossing.get(name, 0) + 1
                rec.log(
                    LOG,
                    rr.TextLog(
                        f"frame {frame.number} ({frame.stamp_s:.2f} s): {name}'s arc crosses "
                        f"{plan.hazard_length_m:.1f} m of ground its map masks (hazard share "
                        f"{plan.hazard_share:.0%}, target {plan.target_distance_m:.1f} m)",
                        level=rr.TextLogLevel.WARN,
                    ),
                )

    def summary(self) -> list[tuple[str, str]]:
        """(label, value) rows for the replay summary."""
        rows = []
        for name in sorted({*self.planned, *self.no_target}):
            planned = self.planned.get(name, 0)
            shares = [v for v in self.shares.get(name, []) if np.isfinite(v)]
            rows.append(
                (
                    f"{name}: plans (frames with a target / without)",
                    f"{planned} / {self.no_target.get(name, 0)}",
                )
            )
            rows.append(
                (
                    f"{name}: arcs crossing masked ground",
                    f"{self.crossing.get(name, 0)} of {planned} (mean hazard share "
                    f"{np.mean(shares) if shares else float('nan'):.1%})",
                )
            )
        return rows
