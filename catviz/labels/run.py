"""``catviz label``: label recordings (:func:`run_label`, from a :class:`LabelRequest`):
one :class:`LabelJob` per recording, here or fanned out over Ray, and the summaries."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

from rich.console import Console
from rich.markup import escape

from catviz.config import ReplayConfig
from catviz.core.console import progress_bar
from catviz.core.errors import CatvizError
from catviz.core.paths import check_output_dir
from catviz.io.bag import recording_name
from catviz.jobs.fanout import WorkerStats, fan_out, path_bytes, summary_rows
from catviz.jobs.resumable import Part, inputs_key
from catviz.labels.backends import make_backend
from catviz.labels.health import HealthThresholds, default_thresholds
from catviz.labels.labeler import DEFAULT_MAX_SEEDLESS_S, LabelSummary, label_recording
from catviz.labels.seeds import SeedParams
from catviz.labels.storage import INDEX, MANIFEST
from catviz.profiles import ProfileSet, RobotProfile


@dataclass(frozen=True)
class LabelJob:
    """One recording's ``catviz label`` run, as a picklable job for :func:`fan_out`."""

    recording: Path
    out: Path
    backend: str
    detector: str | None
    sam: str | None
    config: ReplayConfig
    profile: RobotProfile
    thresholds: HealthThresholds
    seed_params: SeedParams
    start: float | None
    end: float | None
    every: int
    redo: bool
    max_seedless_s: float = DEFAULT_MAX_SEEDLESS_S
    # the recording's part of --out (catviz.jobs.resumable): a rerun keeps a folder it
    # already finished from the same inputs; None: always labelled (frame by frame resume)
    part: Part | None = None


def label_part(job: LabelJob, out: Path, name: str) -> LabelJob:
    """``job`` as the part ``name`` of the job folder ``out``: keyed by the recording, the
    backend's local weights and every option of the job."""
    weights = [Path(w) for w in (job.detector, job.sam) if w and Path(w).exists()]
    key = inputs_key(read=weights, stamped=[job.recording], options=replace(job, part=None))
    return replace(job, part=Part(out, name, key))


def label_job(job: LabelJob, progress=None) -> LabelSummary:
    """Label one recording: the same code path in this process and in a Ray worker (the
    backend is built where it runs). ``progress(done, total)`` after every frame. A
    folder finished from the same inputs, and untouched since, is kept as it is."""
    kept = None if job.redo or job.part is None else job.part.done()
    if kept is not None:
        return LabelSummary.kept(job.out, kept)
    be = make_backend(job.backend, detector=job.detector, sam=job.sam)
    summary = label_recording(
        job.recording,
        job.out,
        be,
        job.config,
        job.profile,
        job.thresholds,
        job.seed_params,
        job.start,
        job.end,
        job.every,
        job.redo,
        progress,
        max_seedless_s=job.max_seedless_s,
    )
    if job.part is not None:
        written = [f for f in (job.out / INDEX, job.out / MANIFEST) if f.is_file()]
        job.part.finish(summary.to_dict(), outputs=written)
    return summary


@dataclass(frozen=True, kw_only=True)
class LabelRequest:
    """``catviz label``'s flags (see its help); ``start`` / ``end`` seconds from the bag's
    first message, ``max_seedless`` seconds, ``bg_height`` metres, the health thresholds
    shares in [0, 1] (``min_confidence`` None: the backend's default), checked when made."""

    recordings: list[Path]
    out: Path
    backend: str = "classic"
    detector: str | None = None
    sam: str | None = None
    profile: str = "wheeled"
    start: float | None = None
    end: float | None = None
    every: int = 1
    min_confidence: float | None = None
    min_iou: float = HealthThresholds.min_iou
    min_support: float = HealthThresholds.min_support
    max_seedless: float = DEFAULT_MAX_SEEDLESS_S
    bg_height: float = SeedParams.bg_height_m
    redo: bool = False
    workers: int = 1
    ray_address: str | None = None
    profiles_file: Path | None = None
    threads: int | None = None
    progress: bool = True
    config: ReplayConfig = field(default_factory=ReplayConfig)  # --config and its flags

    def __post_init__(self) -> None:
        thresholds = self.thresholds()
        for name, v in (
            ("--min-confidence", thresholds.min_confidence),
            ("--min-iou", self.min_iou),
            ("--min-support", self.min_support),
        ):
            if not 0.0 <= v <= 1.0:
                raise CatvizError(f"{name} {v}: must be between 0 and 1")

    def thresholds(self) -> HealthThresholds:
        """The health thresholds: the flags, ``min_confidence`` the backend's default
        when not given."""
        return HealthThresholds(
            default_thresholds(self.backend).min_confidence
            if self.min_confidence is None
            else self.min_confidence,
            self.min_iou,
            self.min_support,
        )


def run_label(req: LabelRequest) -> None:
    """Dense positive masks from the robot's trajectory, with health, for every frame of
    every recording (one labels folder each; a rerun resumes), then one summary line each."""
    from catviz.core.threads import apply_threads

    apply_threads(req.threads)
    missing = [str(r) for r in req.recordings if not r.exists()]
    if missing:
        raise CatvizError(f"{', '.join(missing)}: recording not found")
    names = [recording_name(r) for r in req.recordings]
    if len(set(names)) != len(names):
        raise CatvizError("two recordings share a name; their label folders would collide")
    check_output_dir(req.out, "--out", req.recordings)
    thresholds = req.thresholds()
    prof = ProfileSet.load(req.profiles_file).get_profile(req.profile)  # the command's one set
    make_backend(
        req.backend, detector=req.detector, sam=req.sam
    )  # a bad backend: one line, up front
    folders = [req.out] if len(req.recordings) == 1 else [req.out / n for n in names]
    jobs = [
        LabelJob(
            r,
            f,
            req.backend,
            req.detector,
            req.sam,
            req.config,
            prof,
            thresholds,
            SeedParams(bg_height_m=req.bg_height),
            req.start,
            req.end,
            req.every,
            req.redo,
            req.max_seedless,
        )
        for r, f in zip(req.recordings, folders, strict=True)
    ]
    # each recording is a part of --out: a rerun keeps a folder it finished before
    jobs = [label_part(j, req.out, n) for j, n in zip(jobs, names, strict=True)]
    console = Console(stderr=True)
    if len(jobs) == 1 and req.workers == 1 and req.ray_address is None:
        # one recording here: a bar over its frames (the fan-out's counts recordings)
        with progress_bar(console, transient=True, enabled=req.progress) as bar:
            task = bar.add_task(f"label {names[0]}", total=None)
            summaries = [
                label_job(
                    jobs[0], lambda done, total: bar.update(task, completed=done, total=total)
                )
            ]
        stats: list[WorkerStats] = []
    else:
        summaries, stats = fan_out(
            label_job,
            jobs,
            names,
            workers=req.workers,
            address=req.ray_address,
            sizes=[path_bytes(j.recording) for j in jobs],
            what="recordings to label",
            progress=req.progress,
            log=lambda line: console.print(line, highlight=False, markup=False),
        )
    for s in summaries:
        skipped = sum(s.skipped.values())
        console.print(
            f"{escape(str(s.folder))}: {s.frames} frames, {s.computed} labelled "
            f"({s.proposed} fresh proposals), {s.resumed} resumed, {s.human} human kept, "
            f"{s.unlabelled} unlabelled (no trajectory in view), "
            f"[bold]{s.flagged} flagged[/bold]{escape(flag_detail(s))}"
            + (
                f", {skipped} skipped by the reader ({escape(str(dict(s.skipped)))})"
                if skipped
                else ""
            )
            + f" in {s.seconds:.1f} s. Review: catviz review export "
            + escape(f"{s.folder} --out review/")
        )
    if len(stats) > 1 or req.workers > 1:
        for label, value in summary_rows(stats):
            console.print(f"{label}: {value}", highlight=False, markup=False)


def flag_detail(s: LabelSummary) -> str:
    """`` (confidence 3, temporal IoU 5; 2 from an earlier run)``: what the flags of a
    summary are, by the check that failed; empty when nothing is flagged."""
    if not s.flagged:
        return ""
    parts = [", ".join(f"{kind} {n}" for kind, n in s.reasons.most_common())]
    earlier = s.flagged - s.flagged_now
    if earlier:
        parts.append(f"{earlier} from an earlier run")
    return f" ({'; '.join(p for p in parts if p)})"
