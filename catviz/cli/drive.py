"""``catviz drive``: the options; the work is :func:`catviz.drive.run.run_drive`."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from catviz.cli import options as opts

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


def drive(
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
    geometry: Annotated[
        bool,
        typer.Option(
            "--geometry/--no-geometry",
            help="grid: a geometry layer beside the map, steps and slopes from the "
            "depth beyond the profile's max_step_m / max_slope_deg masked whatever "
            "the map says (an elevation layer, as a deployed stack keeps one).",
        ),
    ] = True,
    checkpoint: opts.CheckpointOpt = None,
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
    progress: opts.ProgressOpt = True,
    threads: opts.ThreadsOpt = None,
) -> None:
    """A closed-loop trial in catworld: render, map, plan, move.

    One ROS 2 bag per trial, with the plan on /catviz/plan. --trials: the success table
    with 95 % Wilson intervals."""
    from catviz.drive.run import DriveRequest, run_drive

    run_drive(
        DriveRequest(
            scene=scene,
            seed=seed,
            profile=profile,
            map_source=map_source,
            planner=planner,
            geometry=geometry,
            checkpoint=checkpoint,
            constant_map=constant_map,
            out=out,
            rate=rate,
            map_every=map_every,
            timeout=timeout,
            start_y=start_y,
            start_back=start_back,
            start_yaw=start_yaw,
            rrd=rrd,
            trials=trials,
            scenes=scenes,
            layouts=layouts,
            profiles=profiles,
            maps=maps,
            pursuit_maps=pursuit_maps,
            starts=starts,
            resume=resume,
            bags=bags,
            workers=workers,
            ray_address=ray_address,
            profiles_file=profiles_file,
            progress=progress,
            threads=threads,
        )
    )
