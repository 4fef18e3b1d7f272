"""The ``catviz drive`` command line: only the options, so the CLI starts fast; the work
is :func:`catviz.drive.trial.drive_trial` and :func:`catviz.drive.trials.run_trials`."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from catviz import options as opts
from catviz.core.assets import trained_checkpoint
from catviz.core.errors import CatvizError
from catviz.core.paths import check_output_dir

MAP_HELP = (
    "Map the planner drives on: cat (the model), prior (its semantic prior alone: "
    "segmenter x vector), uniform (the same checkpoint with every vector all ones), "
    "constant (the mean training trajectory mask, --constant-map) or gt (the "
    "ground-truth mask: the planner's own ceiling)."
)
PLANNER_HELP = (
    "grid: a local grid fused over the last seconds of maps and depth, a search toward "
    "the goal over it, turns on the spot; pursuit: the paper's greedy pure pursuit on "
    "the current map."
)
CONSTANT_NAME = "constant_map.npy"


def default_constant_map(checkpoint: Path | None) -> Path | None:
    """The constant map ``catviz eval`` wrote beside the checkpoint's results
    (``results/seed-0/constant_map.npy``), when there is one."""
    if checkpoint is None:
        return None
    path = Path(checkpoint) / "results" / "seed-0" / CONSTANT_NAME
    return path if path.is_file() else None


def drive_command(
    scene: Annotated[
        str, typer.Option("--scene", help="catworld scene type, e.g. street-kerb.")
    ] = "street-kerb",
    seed: Annotated[
        int,
        typer.Option(
            "--seed",
            min=0,
            max=2**31 - 1,
            help="Layout seed (3000+: held-out layouts); --trials: the first.",
        ),
    ] = 3000,
    profile: Annotated[
        str,
        typer.Option(
            "--profile",
            help="Robot profile that drives; several, comma-separated: one trial each "
            "from the same start.",
        ),
    ] = "wheeled",
    map_source: Annotated[str, typer.Option("--map", help=MAP_HELP)] = "cat",
    planner: Annotated[str, typer.Option("--planner", help=PLANNER_HELP)] = "grid",
    checkpoint: Annotated[
        Path | None,
        typer.Option("--checkpoint", help="CAT checkpoint (default: the shipped model/cat-lite)."),
    ] = None,
    constant_map: Annotated[
        Path | None,
        typer.Option(
            "--constant-map",
            help="The constant map, an (N, N) .npy on the (T + 1) / 2 scale (default: "
            "the checkpoint's results/seed-0/constant_map.npy, written by catviz eval).",
        ),
    ] = None,
    out: Annotated[
        Path,
        typer.Option(
            "--out", help="Folder for the trial's ROS 2 bag (replay it with catviz replay)."
        ),
    ] = Path("drives"),
    rate: Annotated[
        float, typer.Option("--rate", min=0.5, max=30.0, help="Control steps per second.")
    ] = 5.0,
    map_every: Annotated[
        int | None,
        typer.Option(
            "--map-every",
            min=1,
            max=30,
            help="Control steps per perception update (render + map); default 3 for the "
            "grid (it carries the map between updates), 1 for the pursuit.",
        ),
    ] = None,
    timeout: Annotated[
        float, typer.Option("--timeout", min=0.5, max=600.0, help="Trial time limit, seconds.")
    ] = 40.0,
    start_y: Annotated[
        float,
        typer.Option("--start-y", min=-5.0, max=5.0, help="Start offset to the left, metres."),
    ] = 0.0,
    start_back: Annotated[
        float,
        typer.Option(
            "--start-back",
            min=0.0,
            max=4.0,
            help="Start this many metres before the course's start (x = 0, facing the first "
            "obstacle).",
        ),
    ] = 0.0,
    start_yaw: Annotated[
        float,
        typer.Option("--start-yaw", min=-90.0, max=90.0, help="Start heading, degrees from +x."),
    ] = 0.0,
    rrd: Annotated[
        Path | None,
        typer.Option(
            "--rrd",
            help="Also write the trials from above into this Rerun recording: the "
            "terrain, each profile's untraversable ground, driven path and plan per step "
            "(catviz snapshot renders it).",
        ),
    ] = None,
    trials: Annotated[
        bool,
        typer.Option(
            "--trials",
            help="The trials table instead of one trial: --scenes x --layouts x --starts "
            "x --profiles x (--planner on each of --maps, and the pursuit on "
            "--pursuit-maps); --out gets trials.md/.csv/.json, trials-runs.json and "
            "runs/ (one record per trial: a rerun skips the trials already there).",
        ),
    ] = False,
    scenes: Annotated[
        str | None,
        typer.Option(
            "--scenes",
            help="--trials: comma-separated scene types (default: every held-out "
            "type of the test split).",
        ),
    ] = None,
    layouts: Annotated[
        int,
        typer.Option(
            "--layouts", min=1, max=999, help="--trials: layout seeds per scene type, from --seed."
        ),
    ] = 10,
    profiles: Annotated[
        str, typer.Option("--profiles", help="--trials: profiles.")
    ] = "wheeled,legged",
    maps: Annotated[
        str, typer.Option("--maps", help="--trials: maps --planner drives on.")
    ] = "gt,cat,uniform,prior,constant",
    pursuit_maps: Annotated[
        str,
        typer.Option(
            "--pursuit-maps",
            help="--trials: maps the paper's pursuit also drives, as rows of their own "
            "('' for none).",
        ),
    ] = "gt",
    starts: Annotated[
        int, typer.Option("--starts", min=1, max=50, help="--trials: seeded starts per layout.")
    ] = 1,
    resume: Annotated[
        bool,
        typer.Option(
            "--resume/--no-resume",
            help="--trials: reuse the records in --out/runs of trials with the same "
            "settings, checkpoint and profiles.",
        ),
    ] = True,
    bags: Annotated[
        Path | None,
        typer.Option("--bags", help="--trials: also write every trial's bag into this folder."),
    ] = None,
    workers: opts.WorkersOpt = 1,
    ray_address: opts.RayAddressOpt = None,
    profiles_file: opts.ProfilesFileOpt = None,
    progress: Annotated[bool, typer.Option("--progress/--no-progress")] = True,
    threads: opts.ThreadsOpt = None,
) -> None:
    """A closed-loop trial in catworld: render, map, plan, move.

    One ROS 2 bag per trial, with the plan on /catviz/plan. --trials: the success table
    with 95 % Wilson intervals."""
    from catviz.core.threads import apply_threads
    from catviz.drive.trial import MAP_SOURCES, MODEL_MAPS, PLANNERS, TrialConfig

    apply_threads(threads)
    check_output_dir(out, "--out")
    if bags is not None:
        check_output_dir(bags, "--bags")
    if trials and scenes is not None and not [s for s in scenes.split(",") if s.strip()]:
        raise CatvizError(f"--scenes {scenes!r}: no scene named; e.g. --scenes street-kerb")
    if trials and not [p for p in profiles.split(",") if p.strip()]:
        raise CatvizError(f"--profiles {profiles!r}: no profile named; e.g. wheeled,legged")
    names = [m.strip() for m in (maps if trials else map_source).split(",") if m.strip()]
    if not names:
        raise CatvizError(f"--map(s) {maps if trials else map_source!r}: none named")
    pursuit = [m.strip() for m in pursuit_maps.split(",") if m.strip()] if trials else []
    bad = [m for m in [*names, *pursuit] if m not in MAP_SOURCES]
    if bad:
        raise CatvizError(f"--map(s) {', '.join(bad)}: choose from {', '.join(MAP_SOURCES)}")
    if planner not in PLANNERS:
        raise CatvizError(f"--planner {planner}: choose from {', '.join(PLANNERS)}")
    # Names first, before the model loads or a bar starts.
    from catviz.profiles import DEFAULT_PROFILES_PATH, load_profiles
    from catviz.synth.scenes import check_scene_name

    known = load_profiles(profiles_file or DEFAULT_PROFILES_PATH)
    wanted = [p.strip() for p in (profiles if trials else profile).split(",") if p.strip()]
    unknown = [p for p in wanted if p not in known]
    if unknown:
        raise CatvizError(f"--profile(s) {', '.join(unknown)}: not in {', '.join(known)}")
    for name in [s.strip() for s in scenes.split(",") if s.strip()] if trials and scenes else []:
        check_scene_name(name)
    if not trials:
        check_scene_name(scene)
    used = {*names, *pursuit}
    if used & set(MODEL_MAPS) or "constant" in used:
        checkpoint = checkpoint or trained_checkpoint()
    if used & set(MODEL_MAPS) and checkpoint is None:
        raise CatvizError("--map cat/prior/uniform needs a model: pass --checkpoint FOLDER")
    if "constant" in used:
        constant_map = constant_map or default_constant_map(checkpoint)
        if constant_map is None:
            raise CatvizError(
                f"--map constant needs the constant map: pass --constant-map FILE.npy "
                f"(catviz eval writes {CONSTANT_NAME})"
            )
        if not constant_map.is_file():
            raise CatvizError(f"--constant-map {constant_map}: not found")
    from rich.console import Console

    from catviz.core.console import RENDERER_STATUS
    from catviz.planner.grid import compile_search
    from catviz.synth.renderer import compile_renderer

    with Console(stderr=True).status(RENDERER_STATUS):
        compile_renderer()
        compile_search()
    if trials:
        from catviz.catalog import HELD_OUT_SCENE, TRAIN_SCENES
        from catviz.drive.trials import default_arms, run_trials

        chosen = (
            [s.strip() for s in scenes.split(",") if s.strip()]
            if scenes
            else [*TRAIN_SCENES, HELD_OUT_SCENE]
        )
        tables = run_trials(
            chosen,
            seed,
            layouts,
            starts,
            wanted,
            default_arms(names, planner, pursuit),
            out,
            checkpoint=checkpoint,
            constant_map=constant_map,
            timeout_s=timeout,
            rate_hz=rate,
            map_every=map_every,
            bags=bags,
            profiles_file=profiles_file,
            workers=workers,
            ray_address=ray_address,
            resume=resume,
            progress=progress,
        )
        print(tables[0].markdown())
        print(tables[1].markdown())
        print(f"wrote {out}/trials.md (.csv, .json), trials-runs.json and runs/")
        return
    from catviz.drive.trial import MapSources, goal_x

    sources = MapSources()
    if map_source in ("cat", "prior"):
        from catviz.cat.inference import CATRunner

        assert checkpoint is not None
        sources.runner = CATRunner.from_checkpoint(checkpoint)
        opts.use_profiles_file(sources.runner, profiles_file)
    elif map_source == "uniform":
        from catviz.drive.trial import uniform_runner

        assert checkpoint is not None
        sources.uniform = uniform_runner(checkpoint, known)
    elif map_source == "constant":
        from catviz.drive.trials import load_constant

        assert constant_map is not None
        sources.constant = load_constant(constant_map)
    view = None
    if rrd is not None:
        from catviz.drive.view import RoutesView
        from catviz.synth.scenes import build_scene

        world = build_scene(scene, seed)
        view = RoutesView(rrd, world, [known[p] for p in wanted], goal_x(world))
    for name in wanted:
        config = TrialConfig(
            scene,
            seed,
            name,
            map_source,
            rate,
            timeout,
            start_y,
            start_back,
            planner,
            map_every,
            start_yaw,
        )
        result = drive_one(config, out, sources, profiles_file, progress, view)
        print(
            f"{config.name}: {result.outcome} after {result.time_s:.1f} s, "
            f"{result.distance_m:.1f} m driven, {result.turn_steps} of {result.steps} steps "
            f"turning on the spot, {result.crossing_steps} plans crossed ground the map masks"
        )
        print(
            f"wrote {result.bag}; replay it with: catviz replay {result.bag} --plan "
            f"--profiles {name}"
        )
    if view is not None:
        print(f"wrote {view.close()}; render it with: catviz snapshot {rrd} --frame N")


def drive_one(config, out: Path, sources, profiles_file: Path | None, progress: bool, view):
    """One trial under a progress bar, its steps logged to ``view`` (a
    :class:`catviz.drive.view.RoutesView`) when there is one."""
    from catviz.core.console import progress_bar
    from catviz.drive.trial import drive_trial

    def on_step(step: int, t: float, pose: tuple[float, float, float], plan) -> None:
        view.step(config.profile, step, t, pose, plan)

    with progress_bar(enabled=progress) as bar:
        task = bar.add_task(f"drive {config.name}", total=round(config.timeout_s * config.rate_hz))
        return drive_trial(
            config,
            out,
            sources,
            progress=lambda done, total: bar.update(task, completed=done),
            profiles_file=profiles_file,
            on_step=None if view is None else on_step,
        )
