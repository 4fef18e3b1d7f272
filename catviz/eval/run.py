"""``catviz eval``: score a checkpoint on recordings, NaviTrace and/or a real recording
(:func:`run_eval`, from an :class:`EvalRequest`): the per-recording jobs (resumable: each
a part of ``--out``, :mod:`catviz.jobs.resumable`), their fan-out, the tables,
``metrics.json`` and provenance."""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from rich.console import Console
from rich.markup import escape

from catviz.config import ReplayConfig
from catviz.core.assets import DEFAULT_CHECKPOINT
from catviz.core.errors import CatvizError
from catviz.core.paths import check_output_dir
from catviz.eval.defaults import TRACE_WIDTH_FRAC
from catviz.io.holdout import DEFAULT_GAP_M, DEFAULT_HOLDOUT_FRACTION

EVAL_SET = "eval"  # the tables, metrics.json, constant_map.npy: <out>/eval.manifest.json
REAL_SET = "real"  # --real's tables and real.json: <out>/real.manifest.json

if TYPE_CHECKING:
    from catviz.eval.capability import ConstantMap
    from catviz.profiles import ProfileSet, RobotProfile


def _progress(console: Console, enabled: bool):
    from catviz.core.console import progress_bar

    return progress_bar(console, transient=True, enabled=enabled)


@dataclass(frozen=True, kw_only=True)
class EvalRequest:
    """``catviz eval``'s flags (see its help): recordings, NaviTrace and/or a real recording
    to score ``checkpoint`` on, into ``out``; ``trace_width`` a share of the image width,
    ``hold_out_gap`` metres."""

    recordings: list[Path] | None = None
    checkpoint: Path | None = None  # None: the default (catviz.core.assets.DEFAULT_CHECKPOINT)
    out: Path = Path("results")
    profile: str | None = None
    robot: str | None = None
    navitrace: Path | None = None
    navitrace_split: str | None = None
    positives: str = "trajectory"
    every: int = 1
    trace_width: float = TRACE_WIDTH_FRAC
    baselines: bool = True
    prior: Path | None = None
    constant_map: bool = True
    real: Path | None = None
    real_robot: str = "car"
    hold_out_route: float = DEFAULT_HOLDOUT_FRACTION
    hold_out_gap: float = DEFAULT_GAP_M
    baseline_checkpoint: Path | None = None
    dtype: str = "fp32"
    progress: bool = True
    profiles_file: Path | None = None
    workers: int = 1
    ray_address: str | None = None
    threads: int | None = None
    config: ReplayConfig = field(default_factory=ReplayConfig)  # --config and its flags

    def __post_init__(self) -> None:
        if not self.recordings and self.navitrace is None and self.real is None:
            raise CatvizError(
                "nothing to evaluate: give recordings (catviz eval RUN.bag ...), "
                "--navitrace DATA_DIR and/or --real BAG"
            )


def run_eval(req: EvalRequest) -> None:
    """Score ``req.checkpoint`` with the paper's metrics: Tables II and III, and on catworld
    the capability table and the Embodiment AUROC on paired planned paths; an interrupted
    run resumes (the same request again)."""
    checkpoint = req.checkpoint or DEFAULT_CHECKPOINT
    from catviz.core.threads import apply_threads

    apply_threads(req.threads)
    import torch

    from catviz.cat.inference import CATRunner, keep_runner
    from catviz.eval.evaluate import (
        EvalJob,
        evaluate_job,
        evaluate_navitrace,
        kept_results,
        merge_results,
        timed,
        with_part,
    )
    from catviz.eval.tables import (
        capability_table,
        embodiment_table,
        has_ground_truth_metrics,
        planned_path_table,
        table2,
        table3,
        write_json,
        write_table,
    )
    from catviz.jobs import resumable
    from catviz.jobs.fanout import fan_out, path_bytes, summary_rows
    from catviz.profiles import ProfileSet

    paths = [Path(p) for p in req.recordings or []]
    profiles = ProfileSet.load(req.profiles_file)  # the command's one profile set
    if req.real is not None:
        check_output_dir(req.out, "--out", [req.real])
        real_eval(
            req.real,
            checkpoint=checkpoint,
            baseline=req.baseline_checkpoint,
            robot=req.real_robot,
            holdout=req.hold_out_route,
            gap_m=req.hold_out_gap,
            out=req.out,
            config=req.config,
            profiles=profiles,
            progress=req.progress,
        )
        if not paths and req.navitrace is None:
            return
    for p in paths:
        if not p.exists():
            raise CatvizError(f"recording not found: {p}")
    check_output_dir(req.out, "--out", [*paths, *([req.navitrace] if req.navitrace else [])])
    console = Console(stderr=True)
    runner = CATRunner.from_checkpoint(checkpoint, dtype=req.dtype, profiles=profiles, note=print)
    datasets = []
    cmap = None
    stats: list = []
    with _progress(console, req.progress) as bar:
        if paths and req.constant_map:
            task = bar.add_task("constant map", total=None)
            cmap = _constant_map(
                req.prior,
                paths,
                runner.out_size,
                profiles,
                console,
                on_frame=lambda: bar.advance(task),
            )
        if paths:
            from catviz.catalog import TEST_SPLIT

            held_out = all(p.name in TEST_SPLIT or p.stem in TEST_SPLIT for p in paths)
            name = "Held-out split" if held_out else "Recordings"
            options = dict(
                positives=req.positives,
                profile=req.profile,
                robot=req.robot,
                every=req.every,
                baselines=req.baselines,
                constant_map=cmap,
                config=req.config,
                name=name,
            )
            # Each recording's result is kept as a part of --out as it finishes, so a rerun
            # after an interruption evaluates only the recordings still missing.
            jobs = [
                with_part(
                    EvalJob(
                        checkpoint,
                        req.dtype,
                        req.profiles_file,
                        p,
                        options,
                        i == 0,
                        torch.get_num_threads(),
                    ),
                    req.out,
                    f"{i:04d}-{p.name}",
                )
                for i, p in enumerate(paths)
            ]
            kept, todo = kept_results(jobs)
            if kept:
                console.print(
                    resumable.resuming_line(len(kept), len(jobs), "evaluated", req.out),
                    highlight=False,
                    markup=False,
                )
            t0 = time.perf_counter()
            if req.workers == 1 and req.ray_address is None:
                # here: a bar over every frame, the checkpoint already loaded
                keep_runner(runner, checkpoint, req.dtype, req.profiles_file, profiles)
                task = bar.add_task("recordings", total=0)
                frames_total = [0]

                def add_total(n: int) -> None:  # each recording's frames, once indexed
                    frames_total[0] += n
                    bar.update(task, total=frames_total[0])

                done = [evaluate_job(jobs[i], lambda: bar.advance(task), add_total) for i in todo]
                stats = []
            else:
                done, stats = fan_out(
                    evaluate_job,
                    [jobs[i] for i in todo],
                    [paths[i].name for i in todo],
                    workers=req.workers,
                    address=req.ray_address,
                    num_gpus=1.0 if runs_on_cuda(runner) else 0.0,
                    sizes=[path_bytes(paths[i]) for i in todo],
                    what="recordings to evaluate",
                    progress=req.progress,
                    log=lambda line: console.print(line, highlight=False, markup=False),
                )
            results = dict(zip(todo, done, strict=True)) | kept
            merged = merge_results([results[i] for i in range(len(jobs))])
            merged.notes.append(
                f"evaluated {merged.frames} frames in {time.perf_counter() - t0:.0f} s"
            )
            datasets.append(merged)
        if req.navitrace is not None:
            task = bar.add_task("NaviTrace", total=None)
            datasets.append(
                timed(
                    evaluate_navitrace,
                    runner,
                    req.navitrace,
                    profile=req.profile or "wheeled",
                    trace_width_frac=req.trace_width,
                    baselines=req.baselines,
                    split=req.navitrace_split,
                    on_frame=lambda: bar.advance(task),
                )
            )
    tables = [table2(datasets)]
    for d in datasets:
        suffix = (
            ""
            if len(datasets) == 1
            else ("_navitrace" if d.name.startswith("Navi") else "_recordings")
        )
        extra = [capability_table(d), planned_path_table(d)] if has_ground_truth_metrics(d) else []
        for t in (table3(d), embodiment_table(d), *extra):
            t.name += suffix
            tables.append(t)
    from catviz.core.atomic import output_set
    from catviz.core.provenance import command_line, git_commit, portable_path

    # the tables, metrics.json and the constant map land together or not at all
    with output_set(req.out, EVAL_SET) as staged:
        for t in tables:
            write_table(t, staged)
        write_json(
            {
                "command": command_line(),
                "commit": git_commit(),
                "checkpoint": portable_path(checkpoint),
                "datasets": [d.to_dict() for d in datasets],
            },
            staged / "metrics.json",
        )
        if cmap is not None:
            from catviz.eval.capability import save_constant_map

            save_constant_map(cmap, staged / "constant_map.npy")
    for t in tables:
        print(t.markdown())  # stdout, unwrapped: pipe it into a report
    if paths:
        resumable.clear(req.out)  # the tables hold it all now
    for d in datasets:
        for reason, n in sorted(d.skipped_frames.items()):
            console.print(
                f"[yellow]{escape(d.name)}: {n} frames skipped for some metrics: {escape(reason)}"
            )
        for note in d.notes:
            console.print(f"{d.name}: {note}", markup=False)
    for label, value in summary_rows(stats):
        console.print(f"{label}: {value}", highlight=False, markup=False)
    console.print(
        f"wrote {req.out}/ ({', '.join(t.name for t in tables)}: .md .csv .json; "
        "metrics.json" + ("; constant_map.npy" if cmap is not None else "") + ")",
        markup=False,
    )


def real_eval(
    recording: Path,
    *,
    checkpoint: Path,
    baseline: Path | None,
    robot: str,
    holdout: float,
    gap_m: float,
    out: Path,
    config,
    profiles: ProfileSet,
    progress: bool,
) -> None:
    """``--real``: the real-image table (and the segmenter's) into ``out/real*``."""
    from catviz.cat.checkpoint import checkpoint_profiles
    from catviz.core.assets import CATWORLD_CHECKPOINT, trained_checkpoint
    from catviz.eval.real import RealEvalRequest, default_profiles, evaluate_real
    from catviz.eval.tables import write_json, write_table

    if not recording.exists():
        raise CatvizError(f"--real {recording}: not found")
    if baseline is None:
        baseline = trained_checkpoint(CATWORLD_CHECKPOINT)
    cat_profiles = default_profiles(checkpoint_profiles(checkpoint), robot)
    base_profiles = (
        tuple(p if p in checkpoint_profiles(baseline) else "wheeled" for p in cat_profiles)
        if baseline is not None
        else ()
    )
    req = RealEvalRequest(
        recording=recording,
        robot=robot,
        checkpoint=checkpoint,
        profiles=cat_profiles,
        baseline=baseline,
        baseline_profiles=tuple(dict.fromkeys(base_profiles)),
        holdout=holdout,
        gap_m=gap_m,
        config=config,
    )
    console = Console(stderr=True)
    with _progress(console, progress) as bar:
        task = bar.add_task("real held-out frames", total=None)
        result = evaluate_real(
            req,
            profiles,
            on_frame=lambda: bar.advance(task),
            log=lambda line: console.print(line, markup=False, highlight=False),
        )
    from catviz.core.atomic import output_set

    tables = [result.table(), result.segmenter_table(), result.difference_table()]
    with output_set(out, REAL_SET) as staged:  # all of them or none
        for t in tables:
            if t is not None:
                write_table(t, staged)
        write_json(result.to_dict(), staged / "real.json")
    for t in tables:
        if t is not None:
            print(t.markdown())
    names = ", ".join(t.name for t in tables if t is not None)
    console.print(f"wrote {out}/ ({names}: .md .csv .json; real.json)", markup=False)


def runs_on_cuda(runner) -> bool:
    """Whether the runner's model sits on a CUDA device (its Ray tasks then ask for a
    GPU each)."""
    return any(p.is_cuda for p in runner.model.parameters())


def _constant_map(
    prior: Path | None,
    evaluated: list[Path],
    size: int,
    profiles: Mapping[str, RobotProfile],
    console: Console,
    on_frame: Callable[[], None] | None = None,
) -> ConstantMap | None:
    """The constant-map baseline from ``--prior``, or from recordings/ by default (None,
    with a note, when recordings/ has no training runs)."""
    from catviz.catalog import RECORDINGS_DIR
    from catviz.eval.capability import load_constant_map

    exclude = [n for p in evaluated for n in (p.name, p.stem)]
    if prior is not None:
        return load_constant_map(prior, size, profiles, exclude=exclude, on_frame=on_frame)
    try:
        return load_constant_map(RECORDINGS_DIR, size, profiles, exclude=exclude, on_frame=on_frame)
    except CatvizError as exc:
        console.print(f"no constant-map baseline ({exc}); give --prior", markup=False)
        return None
