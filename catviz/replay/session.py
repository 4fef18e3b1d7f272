"""``catviz replay`` as a library call: a :class:`ReplayRequest` (the command's flags,
checked once) and :func:`replay_session`, which picks the sink, the model and the views,
runs :func:`catviz.replay.run.run_replay` and prints the end-of-run summary."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from rich.console import Console
from rich.table import Table

from catviz.config import ReplayConfig
from catviz.core.errors import CatvizError
from catviz.core.startup import startup_without_gc
from catviz.core.threads import apply_threads
from catviz.eval.defaults import MIN_AUROC
from catviz.io.frame import ReplayStats
from catviz.replay.run import run_replay
from catviz.replay.sink import Sink, default_sink, keep_serving
from catviz.replay.views import MetricsView, ModelOptions, PlanView, replay_checkpoint

DTYPES = ("fp32", "bf16")


@dataclass(frozen=True, kw_only=True)
class ReplayRequest:
    """``catviz replay``'s flags. ``recording`` None: the bundled catworld demo;
    ``config``: ``--config`` with the recording flags on top; one of ``save`` (an .rrd),
    ``spawn``, ``connect`` (a viewer URL) and ``serve`` at most (none: the default sink);
    ``start`` / ``end`` seconds from the bag start; ``profiles`` comma-separated (None:
    every profile of the checkpoint; the demo: its own); ``metrics_min_auroc`` in [0, 1].
    Checked when made: the dtype and the one sink."""

    recording: Path | None = None
    config: ReplayConfig = field(default_factory=ReplayConfig)
    save: Path | None = None
    spawn: bool = False
    connect: str | None = None
    serve: bool = False
    start: float | None = None
    end: float | None = None
    every: int = 1
    checkpoint: Path | None = None
    no_model: bool = False
    profiles: str | None = None
    encoder: str | None = None
    segmenter: str | None = None
    dtype: str = "fp32"
    labels: Path | None = None
    metrics: bool = False
    metrics_min_auroc: float = MIN_AUROC
    profiles_file: Path | None = None
    plan: bool = False
    quiet: bool = False
    threads: int | None = None

    def __post_init__(self) -> None:
        if self.dtype not in DTYPES:
            raise CatvizError(f"--dtype {self.dtype!r}: fp32 or bf16")
        chosen = [
            k
            for k, v in (
                ("--save", self.save),
                ("--spawn", self.spawn),
                ("--connect", self.connect),
                ("--serve", self.serve),
            )
            if v
        ]
        if len(chosen) > 1:
            raise CatvizError(f"choose one sink, not {' and '.join(chosen)}")

    def sink(self, recording: Path) -> Sink:
        """Where the stream goes: the one sink asked for, else the default for
        ``recording`` (:func:`catviz.replay.sink.default_sink`)."""
        if self.save is not None:
            return Sink("save", str(self.save))
        if self.spawn:
            return Sink("spawn")
        if self.connect:
            return Sink("connect", self.connect)
        if self.serve:
            return Sink("serve")
        return default_sink(recording)


def replay_session(req: ReplayRequest) -> None:
    """Replay ``req``'s recording into its sink, with the model (the shipped one unless
    ``req.checkpoint`` or ``req.no_model`` says otherwise) and the views asked for; print
    the summary, where a saved file is and how to open it; keep a served viewer up.

    The start-up runs without the cyclic garbage collector, up to the first frame
    (:mod:`catviz.core.startup`: ~0.5 s of CPU before the first frame otherwise)."""
    with startup_without_gc():
        _session(req)


def _session(req: ReplayRequest) -> None:
    console, err_console = Console(), Console(stderr=True)
    apply_threads(req.threads)
    demo = req.recording is None
    recording = default_recording() if req.recording is None else req.recording
    sink = req.sink(recording)
    model_flags = {
        "--checkpoint": req.checkpoint,
        "--profiles": req.profiles,
        "--encoder": req.encoder,
        "--segmenter": req.segmenter,
        "--profiles-file": req.profiles_file,
        "--metrics": req.metrics,
        "--plan": req.plan,
    }
    checkpoint, note = replay_checkpoint(
        req.checkpoint, req.no_model, [k for k, v in model_flags.items() if v]
    )
    if note:
        err_console.print(f"note: {note}", highlight=False)
    model = None
    if checkpoint is not None:
        names = (
            None
            if req.profiles is None
            else [p.strip() for p in req.profiles.split(",") if p.strip()]
        )
        if demo and names is None:
            from catviz.catalog import DEMO_PROFILES

            names = list(DEMO_PROFILES)
        model = ModelOptions(
            checkpoint, names, req.encoder, req.segmenter, req.dtype, req.profiles_file
        )
    result = run_replay(
        recording,
        req.config,
        sink,
        start_s=req.start,
        end_s=req.end,
        every=req.every,
        show_progress=not req.quiet,
        model=model,
        labels_dir=req.labels,
        metrics=MetricsView(req.metrics_min_auroc) if req.metrics else None,
        plans=PlanView() if req.plan else None,
    )
    print_summary(
        result.stats,
        [
            *(result.metrics.summary() if result.metrics else []),
            *(result.plans.summary() if result.plans else []),
        ],
        console,
    )
    if sink.kind == "save":
        target = sink.target
        console.print(
            f"saved {target}; open it with: rerun {target}   (or, in a browser: "
            f"rerun --bind 127.0.0.1 --serve-web {target})",
            highlight=False,
        )
    if result.server is not None:
        keep_serving(result.server)


def print_summary(
    stats: ReplayStats,
    extra: list[tuple[str, str]] | None = None,
    console: Console | None = None,
) -> None:
    """The end-of-run table: frames read, synced, skipped per reason, warnings per kind,
    then any ``extra`` (label, value) rows (--metrics)."""
    console = console or Console()
    table = Table(title="replay summary", show_header=False)
    table.add_column("what")
    table.add_column("count", justify="right")
    table.add_row("frames read", str(stats.frames_read))
    if stats.frames_selected != stats.frames_read:
        table.add_row("frames selected (--every)", str(stats.frames_selected))
    table.add_row("frames shown", str(stats.frames_shown))
    table.add_row("frames synced (depth + pose)", str(stats.frames_synced))
    for reason, n in sorted(stats.skipped.items()):
        table.add_row(f"skipped: {reason}", str(n))
    for kind, n in sorted(stats.warnings.items()):
        table.add_row(f"warning: {kind}", str(n))
    for label, value in extra or []:
        table.add_row(label, value)
    console.print(table)
    for note in stats.notes:
        console.print(f"note: {note}", highlight=False)


def default_recording() -> Path:
    """The bundled demo recording (a checkout's recordings/, a wheel's package data),
    with a one-line error saying where it should be and how to get it."""
    from catviz.catalog import DEFAULT_DEMO_RECORDING

    if not DEFAULT_DEMO_RECORDING.is_dir():
        raise CatvizError(
            f"no recording given and the demo {DEFAULT_DEMO_RECORDING} is missing; pass a bag, "
            "reinstall catviz (its wheel ships the demo), or render a catworld run with: "
            "catviz synth --scene street-kerb --robot legged --seed 3000 --out DIR"
        )
    return DEFAULT_DEMO_RECORDING
