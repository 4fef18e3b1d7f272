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
    recordings = req.recordings
    out = req.out
    backend = req.backend
    detector = req.detector
    sam = req.sam
    profile = req.profile
    start = req.start
    end = req.end
    every = req.every
    max_seedless = req.max_seedless
    bg_height = req.bg_height
    redo = req.redo
    workers = req.workers
    ray_address = req.ray_address
    profiles_file = req.profiles_file
    threads = req.threads
    from catviz.core.threads import apply_threads

    apply_threads(threads)
    missing = [str(r) for r in recordings if not r.exists()]
    if missing:
        raise CatvizError(f"{', '.join(missing)}: recording not found")
    names = [recording_name(r) for r in recordings]
    if len(set(names)) != len(names):
        raise CatvizError("two recordings share a name; their label folders would collide")
    check_output_dir(out, "--out", recordings)
    thresholds = req.thresholds()
    prof = ProfileSet.load(profiles_file).get_profile(profile)  # the command's one set
    config = req.config
    make_backend(backend, detector=detector, sam=sam)  # a bad backend: one line, up front
    folders = [out] if len(recordings) == 1 else [out / n for n in names]
    jobs = [
        LabelJob(
            r,
            f,
            backend,
            detector,
            sam,
            config,
            prof,
            thresholds,
            SeedParams(bg_height_m=bg_height),
            start,
            end,
            every,
            redo,
            max_seedless,
        )
        for r, f in zip(recordings, folders, strict=True)
    ]
    # each recording is a part of --out: a rerun keeps a folder it finished before
    jobs = [label_part(j, out, n) for j, n in zip(jobs, names, strict=True)]
    console = Console(stderr=True)
    if len(jobs) == 1 and workers == 1 and ray_address is None:
        # one recording here: a bar over its frames (the fan-out's counts recordings)
        with progress_bar(console, transient=True) as bar:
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
            workers=workers,
            address=ray_address,
            sizes=[path_bytes(j.recording) for j in jobs],
            what="recordings to label",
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
    if len(stats) > 1 or workers > 1:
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
