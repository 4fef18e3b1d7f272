"""``catviz replay``: stream a recording through the pipeline into a Rerun sink."""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from urllib.parse import urlparse

import numpy as np
import rerun as rr
from rich.progress import Progress

from catviz.config import ReplayConfig
from catviz.console import progress_bar
from catviz.errors import CatvizError, SinkError
from catviz.eval.defaults import MIN_AUROC
from catviz.eval.metrics import FrameAverages
from catviz.io.bag import NS_PER_S, recording_name
from catviz.io.sync import FrameSource, RecordingIndex, ReplayStats
from catviz.options import use_profiles_file
from catviz.paths import check_output_file
from catviz.pipeline import Pipeline
from catviz.procs import start_group, stop_group
from catviz.profiles import RobotProfile, get_profile, load_profiles
from catviz.topics import gt_traversable_topic
from catviz.viz.blueprint import replay_blueprint
from catviz.viz.log import (
    ScalarColumns,
    gt_entity,
    log_frame,
    log_labels,
    log_labels_static,
    log_model_static,
    log_plan_static,
    log_scalar,
    log_static,
    rgb_archetype,
)
from catviz.viz.paths import LOG, path_metric

APP_ID = "catviz"
SERVE_GRPC_PORT = 9876
SERVE_WEB_PORT = 9090
MAX_STATIC_PATH_POINTS = 5000
# The SDK queues logged data for its writer thread without bound; waiting for it every
# so many frames keeps memory flat when logging outpaces the disk or the viewer.
FLUSH_EVERY_FRAMES = 50
FLUSH_TIMEOUT_S = 60.0  # a viewer or server that went away must not hang the replay
SAVE_FLUSH_TIMEOUT_S = 20.0  # a local file that takes longer has stopped (a full disk)


@dataclass
class Sink:
    """Where the stream goes: exactly one of save / spawn / connect / serve."""

    kind: str  # "save" | "spawn" | "connect" | "serve"
    target: str | None = None  # file path for save, URL for connect


def has_display() -> bool:
    """Whether a native viewer window can open here."""
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def default_sink(path: Path) -> Sink:
    """Spawn a viewer when there is a display, else save ``<recording-name>.rrd`` here."""
    if has_display():
        return Sink("spawn")
    return Sink("save", f"{recording_name(path)}.rrd")


def _recorded_path(index: RecordingIndex) -> np.ndarray:
    """Positions (N, 3) of the base over the whole recording, for the static 3D path."""
    if index.world_frame is None:
        return np.zeros((0, 3))
    stamps = index.tf.samples(index.base_frame)
    if len(stamps) == 0:
        return np.zeros((0, 3))
    stamps = stamps[:: max(1, len(stamps) // MAX_STATIC_PATH_POINTS)]
    res = index.tf.lookup_many(index.world_frame, index.base_frame, stamps)
    return res.T[res.ok, :3, 3]


def _start_server(rec: rr.RecordingStream, blueprint) -> subprocess.Popen:
    """A gRPC + web viewer server bound to 127.0.0.1 only, fed by this recording stream.

    The SDK's own serve_grpc() listens on every interface; the ``rerun`` CLI takes --bind.
    """
    exe = shutil.which("rerun") or sys.executable
    args = [] if exe != sys.executable else ["-m", "rerun"]
    proc = start_group(
        [exe, *args, "--bind", "127.0.0.1", "--serve-web", "--port", str(SERVE_GRPC_PORT),
         "--web-viewer-port", str(SERVE_WEB_PORT)],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )
    try:
        time.sleep(1.0)
        if proc.poll() is not None:
            raise CatvizError(
                f"could not start the Rerun server on 127.0.0.1:{SERVE_GRPC_PORT} "
                "(is another viewer using the port?)"
            )
        rec.connect_grpc(f"rerun+http://127.0.0.1:{SERVE_GRPC_PORT}/proxy",
                         default_blueprint=blueprint)
    except BaseException:  # interrupted or failed while starting: leave nothing behind
        stop_group(proc)
        raise
    return proc


def _check_listening(url: str) -> None:
    """Fail fast when nothing listens at a --connect URL (the SDK would retry, then drop
    everything it logged with only a log line)."""
    parsed = urlparse(url)
    if parsed.scheme not in ("rerun", "rerun+http", "rerun+https") or not parsed.hostname:
        raise CatvizError(f"--connect {url!r}: expected rerun+http://HOST:PORT/proxy")
    port = parsed.port or SERVE_GRPC_PORT
    try:
        with socket.create_connection((parsed.hostname, port), timeout=3.0):
            pass
    except OSError as exc:
        raise CatvizError(
            f"--connect {url}: nothing answers at {parsed.hostname}:{port} ({exc.strerror or exc});"
            " start a viewer there (rerun) or use --save FILE.rrd"
        ) from None


def flush(rec: rr.RecordingStream, sink: Sink) -> None:
    """Wait (at most ``SAVE_FLUSH_TIMEOUT_S`` for a file, ``FLUSH_TIMEOUT_S`` for a
    viewer) until the sink has everything logged so far; a sink that stopped accepting
    data (a full disk, a file over its size limit, a viewer that went away) is a
    :class:`SinkError` (one line, the process ends) instead of a traceback or a hang."""
    timeout = SAVE_FLUSH_TIMEOUT_S if sink.kind == "save" else FLUSH_TIMEOUT_S
    try:
        rec.flush(timeout_sec=timeout)
    except RuntimeError as exc:
        where = f"--save {sink.target}" if sink.kind == "save" else f"the {sink.kind} sink"
        hint = "is the disk full or the file too large for it?" if sink.kind == "save" \
            else "did the viewer close?"
        raise SinkError(f"{where}: writing stopped ({str(exc).splitlines()[0]}); "
                        f"{hint}") from None


def open_stream(sink: Sink, name: str, blueprint) -> tuple[rr.RecordingStream, Path | None,
                                                           subprocess.Popen | None]:
    """A recording stream connected to the sink; for "save", a temp file to rename at the end."""
    rec = rr.RecordingStream(APP_ID, recording_id=name)
    rec.send_recording_name(name)
    tmp: Path | None = None
    server = None
    if sink.kind == "save":
        final = check_output_file(Path(sink.target or f"{name}.rrd"), "--save")
        tmp = final.with_name(f".{final.name}.partial")
        rec.save(tmp, default_blueprint=blueprint)
    elif sink.kind == "spawn":
        if not has_display():
            raise CatvizError("--spawn needs a display and none is set (DISPLAY/WAYLAND_DISPLAY);"
                              " use --save FILE.rrd or --serve instead")
        try:
            rec.spawn(default_blueprint=blueprint)
        except Exception as exc:
            raise CatvizError(f"could not spawn the Rerun viewer ({exc}); use --save FILE.rrd") \
                from None
    elif sink.kind == "connect":
        _check_listening(sink.target or "")
        rec.connect_grpc(sink.target, default_blueprint=blueprint)
    elif sink.kind == "serve":
        server = _start_server(rec, blueprint)
    else:  # pragma: no cover - the CLI only builds the kinds above
        raise ValueError(sink.kind)
    return rec, tmp, server


@dataclass
class ModelOptions:
    """Replay through the CAT model: a checkpoint folder and the profiles to score."""

    checkpoint: Path
    profiles: list[str]
    encoder: str | None = None  # override the checkpoint's encoder id or folder
    segmenter: str | None = None  # override the checkpoint's segmenter id or folder
    dtype: str = "fp32"
    # A profiles file whose vectors replace the checkpoint's for the profiles it names
    # (e.g. from ``catviz profiles derive``), and whose footprints the views use.
    profiles_file: Path | None = None


def load_model(options: ModelOptions, fallback: RobotProfile):
    """The CATRunner and the RobotProfile (footprint) of each requested profile."""
    from catviz.cat.inference import CATRunner

    runner = CATRunner.from_checkpoint(options.checkpoint, encoder=options.encoder,
                                       segmenter=options.segmenter, dtype=options.dtype)
    use_profiles_file(runner, options.profiles_file)
    known = load_profiles(options.profiles_file)
    unknown = [p for p in options.profiles if p not in runner.profiles]
    if unknown:
        raise CatvizError(
            f"--profiles {','.join(unknown)}: not in checkpoint {options.checkpoint} "
            f"(it has {', '.join(runner.profiles)})"
        )
    return runner, [known.get(name, fallback) for name in options.profiles]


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
        return cls(load_labels(folder), str(manifest.get("profile", "wheeled")),
                   float(thresholds.get("min_confidence", 0.0)),
                   float(thresholds.get("min_iou", 0.0)))

    def log(self, rec: rr.RecordingStream, result, jpeg_quality: int) -> None:
        frame = result.frame
        gt = frame.ground_truth.get(gt_traversable_topic(self.profile))
        log_labels(rec, frame, rgb_archetype(frame, jpeg_quality),
                   self.by_stamp.get(frame.stamp_ns), result.trajectory,
                   None if gt is None else gt > 0, self.min_confidence, self.min_iou)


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

    def log(self, rec: rr.RecordingStream, result, columns: ScalarColumns | None = None
            ) -> None:
        from catviz.eval.masks import to_square
        from catviz.eval.metrics import path_metrics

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
                rec.log(LOG, rr.TextLog(
                    f"frame {result.frame.index} ({result.frame.stamp_s:.2f} s): {name} "
                    f"AUROC {m['auroc']:.2f} < {self.min_auroc:.2f}",
                    level=rr.TextLogLevel.WARN))

    def summary(self) -> list[tuple[str, str]]:
        """(label, value) rows for the replay summary."""
        rows = []
        for name, avg in self.values.items():
            means, counts = avg.means(), avg.counts()
            rows.append((f"{name}: mean AUROC / AUPRC / Ext.Act.@90R",
                         f"{means.get(f'{name}/auroc', float('nan')):.3f} / "
                         f"{means.get(f'{name}/auprc', float('nan')):.3f} / "
                         f"{means.get(f'{name}/ext_act_90r', float('nan')):.3f} over "
                         f"{counts.get(f'{name}/auroc', 0)} frames "
                         f"({avg.skipped.get(f'{name}/auroc', 0)} without a path)"))
            rows.append((f"{name}: frames with AUROC < {self.min_auroc:.2f}",
                         str(self.low.get(name, 0))))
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
                rec.log(LOG, rr.TextLog(
                    f"frame {frame.index} ({frame.stamp_s:.2f} s): {name}'s arc crosses "
                    f"{plan.hazard_length_m:.1f} m of ground its map masks (hazard share "
                    f"{plan.hazard_share:.0%}, target {plan.target_distance_m:.1f} m)",
                    level=rr.TextLogLevel.WARN))

    def summary(self) -> list[tuple[str, str]]:
        """(label, value) rows for the replay summary."""
        rows = []
        for name in sorted({*self.planned, *self.no_target}):
            planned = self.planned.get(name, 0)
            shares = [v for v in self.shares.get(name, []) if np.isfinite(v)]
            rows.append((f"{name}: plans (frames with a target / without)",
                         f"{planned} / {self.no_target.get(name, 0)}"))
            rows.append((f"{name}: arcs crossing masked ground",
                         f"{self.crossing.get(name, 0)} of {planned} (mean hazard share "
                         f"{np.mean(shares) if shares else float('nan'):.1%})"))
        return rows


@dataclass
class ReplayResult:
    """Counts for the summary, and the local server process when serving (--serve)."""

    stats: ReplayStats
    server: subprocess.Popen | None = None
    metrics: MetricsView | None = None
    plans: PlanView | None = None


def run_replay(
    path: Path,
    config: ReplayConfig,
    sink: Sink,
    start_s: float | None = None,
    end_s: float | None = None,
    every: int = 1,
    show_progress: bool = True,
    model: ModelOptions | None = None,
    labels_dir: Path | None = None,
    metrics: MetricsView | None = None,
    plans: PlanView | None = None,
) -> ReplayResult:
    """Replay one recording into ``sink``; returns the counts for the summary.

    ``metrics`` (needs ``model``): per-frame path metrics per profile as time series;
    ``plans`` (needs ``model``): each profile's pure-pursuit plan on its map."""
    name = recording_name(path)
    if sink.kind == "save":  # before any work, and never onto the recording itself
        check_output_file(Path(sink.target or f"{name}.rrd"), "--save", [path])
    profile = get_profile(config.profile)
    source = FrameSource(path, config, profile, start_s=start_s, end_s=end_s, every=every)
    index = source.index
    gt_entities = sorted({e for t in index.choice.ground_truth if (e := gt_entity(t))})
    runner, model_profiles = (None, []) if model is None else load_model(model, profile)
    labels = None if labels_dir is None else LabelsView.load(labels_dir)
    if metrics is not None and model is None:
        raise CatvizError("--metrics scores the model's maps: add --checkpoint FOLDER")
    if plans is not None and model is None:
        raise CatvizError("--plan plans on the model's maps: add --checkpoint FOLDER")
    blueprint = replay_blueprint(gt_entities, [p.name for p in model_profiles],
                                 labels=labels is not None, metrics=metrics is not None,
                                 plan=plans is not None)
    pipeline = Pipeline(config, profile, runner, model_profiles, plan=plans is not None)
    expected = max(1, index.counts.get(index.choice.rgb, 0) // every)
    past: deque[tuple[int, np.ndarray]] = deque()
    past_ns = int(config.trajectory.past_s * NS_PER_S)
    static_done = False
    rec, tmp, server = open_stream(sink, name, blueprint)
    # A file is read after the replay: its time series can go in batches (far fewer
    # calls); a live viewer gets every value as it happens.
    columns = ScalarColumns() if sink.kind == "save" else None
    t0 = time.perf_counter()
    try:
        with progress_bar(fields="{task.fields[rate]}", remaining=True) as bar:
            task = bar.add_task(f"replay {name}", total=expected, rate="", visible=show_progress)
            for frame in source:
                if not static_done:
                    log_static(rec, frame.camera, _recorded_path(index), bool(gt_entities),
                               config.viz.depth_max_m)
                    if runner is not None:
                        log_model_static(rec, runner.class_names,
                                         [p.name for p in model_profiles],
                                         (frame.width, frame.height), runner.out_size)
                    if labels is not None:
                        log_labels_static(rec, labels.min_confidence, labels.min_iou)
                    if plans is not None:
                        log_plan_static(rec, [p.name for p in model_profiles])
                    static_done = True
                result = pipeline.process(frame)
                if frame.T_world_base is not None:
                    past.append((frame.stamp_ns, frame.T_world_base[:3, 3]))
                while past and past[0][0] < frame.stamp_ns - past_ns:
                    past.popleft()
                log_frame(rec, result, np.array([p for _, p in past]), config.viz, columns,
                          planning=plans is not None)
                if labels is not None:
                    labels.log(rec, result, config.viz.jpeg_quality)
                if metrics is not None:
                    metrics.log(rec, result, columns)
                if plans is not None:
                    plans.log(rec, result)
                _log_skips(rec, source, bar)
                if frame.index % FLUSH_EVERY_FRAMES == FLUSH_EVERY_FRAMES - 1:
                    if columns is not None:
                        columns.send(rec)
                    flush(rec, sink)
                fps = (frame.index + 1) / max(time.perf_counter() - t0, 1e-9)
                bar.update(task, completed=frame.index + 1, rate=f"{fps:.0f} frames/s")
        if columns is not None:
            columns.send(rec)
        flush(rec, sink)
        rec.disconnect()
        stats = source.stats
        if stats.frames_shown == 0:
            why = ", ".join(f"{n} {r}" for r, n in stats.skipped.items()) or "no colour image"
            raise CatvizError(f"{path}: no frame could be shown ({why}); see: catviz info {path}")
        if tmp is not None:
            os.replace(tmp, Path(sink.target or f"{name}.rrd"))
    except BaseException:
        if server is not None:  # a failed or interrupted replay leaves no server behind
            stop_group(server)
        raise
    finally:
        if tmp is not None and tmp.exists():
            tmp.unlink()
    return ReplayResult(stats, server, metrics, plans)


def _log_skips(rec: rr.RecordingStream, source: FrameSource, bar: Progress) -> None:
    """Skipped frames go to the viewer's log and to the terminal, then are cleared."""
    for line in source.skip_log:
        rec.log(LOG, rr.TextLog(line, level=rr.TextLogLevel.WARN))
        bar.console.print(f"[yellow]warning:[/] {line}", highlight=False)
    source.skip_log.clear()


def keep_serving(server: subprocess.Popen) -> None:
    """Block until Ctrl-C, so viewers can keep loading from the local server."""
    print(
        f"serving on http://127.0.0.1:{SERVE_WEB_PORT}/?url=rerun%2Bhttp://127.0.0.1:"
        f"{SERVE_GRPC_PORT}/proxy  (native: rerun --connect rerun+http://127.0.0.1:"
        f"{SERVE_GRPC_PORT}/proxy); Ctrl-C to stop"
    )
    try:
        server.wait()
    except KeyboardInterrupt:
        pass
    finally:
        stop_group(server)
