"""``catviz eval``: a thin command wrapper (options only here; the work is in
:mod:`catviz.eval.evaluate`, imported when the command runs so that ``catviz --help``
stays fast)."""

from __future__ import annotations

import shutil
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer
from rich.console import Console
from rich.markup import escape

from catviz import options as opts
from catviz.core.assets import SHIPPED_CHECKPOINT
from catviz.core.errors import CatvizError
from catviz.core.paths import check_output_dir
from catviz.eval.defaults import TRACE_WIDTH_FRAC
from catviz.io.holdout import DEFAULT_GAP_M, DEFAULT_HOLDOUT_FRACTION
from catviz.profiles import DEFAULT_PROFILES_PATH

PARTS_DIR = ".parts"  # per-recording results of an unfinished eval, under --out

if TYPE_CHECKING:
    from catviz.eval.capability import ConstantMap
    from catviz.profiles import RobotProfile


def _progress(console: Console, enabled: bool):
    from catviz.core.console import progress_bar

    return progress_bar(console, transient=True, enabled=enabled)


def eval_command(
    recordings: Annotated[
        list[Path] | None,
        typer.Argument(help="Recordings (ROS 1 .bag, ROS 2 bag folders) to evaluate on."),
    ] = None,
    checkpoint: Annotated[
        Path, typer.Option("--checkpoint", help="CAT checkpoint folder.")
    ] = SHIPPED_CHECKPOINT,
    out: Annotated[
        Path,
        typer.Option(
            "--out",
            help="Results folder: table2/table3/embodiment (and on catworld "
            "capability/planned_paths) as .md, .csv, .json, metrics.json and "
            "constant_map.npy.",
        ),
    ] = Path("results"),
    profile: Annotated[
        str | None,
        typer.Option(
            "--profile",
            help="Profile scored in Table II. Default: each recording's own robot "
            "(recordings), wheeled (NaviTrace, as in the paper).",
        ),
    ] = None,
    robot: Annotated[
        str | None,
        typer.Option(
            "--robot",
            help="The profile of the robot that recorded the recordings (its "
            "footprint makes the trajectory mask). Default: catworld's metadata "
            "or the name's `_<profile>` suffix.",
        ),
    ] = None,
    navitrace: Annotated[
        Path | None,
        typer.Option(
            "--navitrace",
            help="A NaviTrace-format folder (images + JSON/JSONL/Parquet index) "
            "to evaluate on as well.",
        ),
    ] = None,
    navitrace_split: Annotated[
        str | None,
        typer.Option(
            "--navitrace-split",
            help="Only index files of this split (the hub's 'validation'; "
            "its 'test' split has no public traces).",
        ),
    ] = None,
    positives: Annotated[
        str,
        typer.Option(
            "--positives",
            help="Positive masks on recordings: 'trajectory' (the robot's own "
            "safety-buffered future path) or 'gt' (catworld's ground-truth "
            "traversable mask of the profile).",
        ),
    ] = "trajectory",
    every: Annotated[int, typer.Option("--every", min=1, help="Evaluate every N-th frame.")] = 1,
    trace_width: Annotated[
        float,
        typer.Option(
            "--trace-width",
            min=0.001,
            max=1.0,
            help="NaviTrace traces: width drawn, as a share of the image width (the safety "
            "buffer).",
        ),
    ] = TRACE_WIDTH_FRAC,
    baselines: Annotated[
        bool,
        typer.Option(
            "--baselines/--no-baselines",
            help="Also score the semantic prior and the uniform capability baselines.",
        ),
    ] = True,
    prior: Annotated[
        Path | None,
        typer.Option(
            "--prior",
            help="The constant-map baseline: a folder of recordings whose training "
            "runs (not held-out, not evaluated) give the mean safety-buffered "
            "trajectory mask, or an .npy (N, N) array (e.g. a previous "
            "OUT/constant_map.npy). Default: recordings/ when it has training "
            "runs.",
        ),
    ] = None,
    constant_map: Annotated[
        bool,
        typer.Option(
            "--constant-map/--no-constant-map",
            help="Score the constant-map baseline on recordings.",
        ),
    ] = True,
    real: Annotated[
        Path | None,
        typer.Option(
            "--real",
            help="A real robot's recording: score ground above obstacles (from its depth) "
            "within image rows on the held-out end of its route, beside the position prior "
            "and the catworld-only model.",
        ),
    ] = None,
    real_robot: Annotated[
        str, typer.Option("--real-robot", help="The profile that drove --real.")
    ] = "car",
    hold_out_route: Annotated[
        float,
        typer.Option(
            "--hold-out-route",
            help="--real: the share of the route at its end that was never trained on.",
        ),
    ] = DEFAULT_HOLDOUT_FRACTION,
    hold_out_gap: Annotated[
        float,
        typer.Option(
            "--hold-out-gap", help="--real: metres of route before it that were left out too."
        ),
    ] = DEFAULT_GAP_M,
    baseline_checkpoint: Annotated[
        Path | None,
        typer.Option(
            "--baseline-checkpoint",
            help="--real: the catworld-only checkpoint scored beside --checkpoint "
            "(default: the catworld-only model/cat-lite).",
        ),
    ] = None,
    dtype: Annotated[str, typer.Option("--dtype", help="fp32 or bf16.")] = "fp32",
    progress: Annotated[bool, typer.Option("--progress/--no-progress")] = True,
    config_file: opts.ConfigOpt = None,
    rgb_topic: opts.RgbOpt = None,
    depth_topic: opts.DepthOpt = None,
    camera_info_topic: opts.InfoOpt = None,
    pose_topic: opts.PoseOpt = None,
    intrinsics: opts.IntrinsicsOpt = None,
    profiles_file: opts.ProfilesFileOpt = None,
    workers: opts.WorkersOpt = 1,
    ray_address: opts.RayAddressOpt = None,
    threads: opts.ThreadsOpt = None,
) -> None:
    """Score a checkpoint with the paper's metrics: Tables II and III, and more on catworld.

    On catworld also the capability table and the Embodiment AUROC on paired planned paths.

    An interrupted run resumes: run the same command again."""
    from catviz.core.threads import apply_threads

    apply_threads(threads)
    import torch

    from catviz.cat.inference import CATRunner
    from catviz.eval.evaluate import (
        _RUNNERS,
        EvalJob,
        evaluate_job,
        evaluate_navitrace,
        load_part,
        merge_results,
        timed,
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
    from catviz.jobs.fanout import fan_out, path_bytes, summary_rows
    from catviz.profiles import load_profiles

    paths = [Path(p) for p in recordings or []]
    if not paths and navitrace is None and real is None:
        raise CatvizError(
            "nothing to evaluate: give recordings (catviz eval RUN.bag ...), "
            "--navitrace DATA_DIR and/or --real BAG"
        )
    if real is not None:
        check_output_dir(out, "--out", [real])
        real_eval(
            real,
            checkpoint=checkpoint,
            baseline=baseline_checkpoint,
            robot=real_robot,
            holdout=hold_out_route,
            gap_m=hold_out_gap,
            out=out,
            config=opts.recording_config(
                config_file, rgb_topic, depth_topic, camera_info_topic, pose_topic, intrinsics
            ),
            profiles_file=profiles_file,
            progress=progress,
        )
        if not paths and navitrace is None:
            return
    for p in paths:
        if not p.exists():
            raise CatvizError(f"recording not found: {p}")
    check_output_dir(out, "--out", [*paths, *([navitrace] if navitrace else [])])
    config = opts.recording_config(
        config_file, rgb_topic, depth_topic, camera_info_topic, pose_topic, intrinsics
    )
    console = Console(stderr=True)
    runner = CATRunner.from_checkpoint(checkpoint, dtype=dtype)
    opts.use_profiles_file(runner, profiles_file)
    profiles = load_profiles(profiles_file or DEFAULT_PROFILES_PATH)
    datasets = []
    cmap = None
    stats: list = []
    with _progress(console, progress) as bar:
        if paths and constant_map:
            task = bar.add_task("constant map", total=None)
            cmap = _constant_map(
                prior, paths, runner.out_size, profiles, console, on_frame=lambda: bar.advance(task)
            )
        if paths:
            from catviz.catalog import TEST_SPLIT

            held_out = all(p.name in TEST_SPLIT or p.stem in TEST_SPLIT for p in paths)
            name = "Held-out split" if held_out else "Recordings"
            options = dict(
                positives=positives,
                profile=profile,
                robot=robot,
                every=every,
                baselines=baselines,
                constant_map=cmap,
                config=config,
                name=name,
            )
            # Each recording's result is kept in <out>/.parts/ as it finishes, so a rerun
            # after an interruption evaluates only the recordings still missing.
            part_dir = out / PARTS_DIR
            part_dir.mkdir(parents=True, exist_ok=True)
            jobs = [
                EvalJob(
                    checkpoint,
                    dtype,
                    profiles_file,
                    p,
                    options,
                    i == 0,
                    torch.get_num_threads(),
                    part_dir / f"{i:04d}-{p.name}.json",
                )
                for i, p in enumerate(paths)
            ]
            kept = {i: r for i, j in enumerate(jobs) if (r := load_part(j)) is not None}
            todo = [i for i in range(len(jobs)) if i not in kept]
            if kept:
                console.print(
                    f"resuming: {len(kept)} of {len(jobs)} recordings already evaluated "
                    f"(kept in {part_dir})",
                    highlight=False,
                    markup=False,
                )
            t0 = time.perf_counter()
            if workers == 1 and ray_address is None:
                # here: a bar over every frame, the checkpoint already loaded
                _RUNNERS[(str(checkpoint), dtype, str(profiles_file))] = runner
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
                    workers=workers,
                    address=ray_address,
                    num_gpus=1.0 if runs_on_cuda(runner) else 0.0,
                    sizes=[path_bytes(paths[i]) for i in todo],
                    what="recordings to evaluate",
                    progress=progress,
                    log=lambda line: console.print(line, highlight=False, markup=False),
                )
            results = dict(zip(todo, done, strict=True)) | kept
            merged = merge_results([results[i] for i in range(len(jobs))])
            merged.notes.append(
                f"evaluated {merged.frames} frames in {time.perf_counter() - t0:.0f} s"
            )
            datasets.append(merged)
        if navitrace is not None:
            task = bar.add_task("NaviTrace", total=None)
            datasets.append(
                timed(
                    evaluate_navitrace,
                    runner,
                    navitrace,
                    profile=profile or "wheeled",
                    trace_width_frac=trace_width,
                    baselines=baselines,
                    split=navitrace_split,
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
    for t in tables:
        write_table(t, out)
        print(t.markdown())  # stdout, unwrapped: pipe it into a report
    from catviz.core.provenance import command_line, git_commit, portable_path

    write_json(
        {
            "command": command_line(),
            "commit": git_commit(),
            "checkpoint": portable_path(checkpoint),
            "datasets": [d.to_dict() for d in datasets],
        },
        out / "metrics.json",
    )
    if cmap is not None:
        from catviz.eval.capability import save_constant_map

        save_constant_map(cmap, out / "constant_map.npy")
    if paths:
        shutil.rmtree(out / PARTS_DIR, ignore_errors=True)  # the tables hold it all now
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
        f"wrote {out}/ ({', '.join(t.name for t in tables)}: .md .csv .json; "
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
    profiles_file: Path | None,
    progress: bool,
) -> None:
    """``--real``: the real-image table (and the segmenter's) into ``out/real*``."""
    from catviz.cat.checkpoint import checkpoint_profiles
    from catviz.core.assets import CATWORLD_CHECKPOINT, trained_checkpoint
    from catviz.eval.real import RealEvalRequest, default_profiles, evaluate_real
    from catviz.eval.tables import write_json, write_table
    from catviz.profiles import load_profiles

    if not recording.exists():
        raise CatvizError(f"--real {recording}: not found")
    profiles = load_profiles(profiles_file or DEFAULT_PROFILES_PATH)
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
    tables = [result.table(), result.segmenter_table(), result.difference_table()]
    for t in tables:
        if t is not None:
            write_table(t, out)
            print(t.markdown())
    write_json(result.to_dict(), out / "real.json")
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
    profiles: dict[str, RobotProfile],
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
