"""The ``catviz drive`` command line: only the options, so the CLI starts fast; the work
is :func:`catviz.drive.trial.drive_trial`."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from catviz import options as opts
from catviz.assets import trained_checkpoint
from catviz.errors import CatvizError
from catviz.paths import check_output_dir

MAP_HELP = (
    "Map the planner drives on: cat (the model), prior (its semantic prior alone: "
    "segmenter x vector) or gt (the ground-truth mask: the planner's own ceiling)."
)


def drive_command(
    scene: Annotated[
        str, typer.Option("--scene", help="catworld scene type, e.g. street-kerb.")
    ] = "street-kerb",
    seed: Annotated[
        int,
        typer.Option("--seed", min=0, max=2**31 - 1, help="Layout seed (3000+: held-out layouts)."),
    ] = 3000,
    profile: Annotated[
        str, typer.Option("--profile", help="Robot profile that drives.")
    ] = "wheeled",
    map_source: Annotated[str, typer.Option("--map", help=MAP_HELP)] = "cat",
    checkpoint: Annotated[
        Path | None,
        typer.Option("--checkpoint", help="CAT checkpoint (default: the shipped model/cat-lite)."),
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
    trials: Annotated[
        bool,
        typer.Option(
            "--trials",
            help="The trials table instead of one trial: every --scenes x "
            "--profiles x --maps from --starts seeded starts; --out gets "
            "trials.md/.csv/.json and trials-runs.json.",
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
    profiles: Annotated[
        str, typer.Option("--profiles", help="--trials: profiles.")
    ] = "wheeled,legged",
    maps: Annotated[
        str, typer.Option("--maps", help="--trials: maps (cat, prior, gt).")
    ] = "cat,prior,gt",
    starts: Annotated[
        int, typer.Option("--starts", min=1, max=50, help="--trials: seeded starts per cell.")
    ] = 3,
    bags: Annotated[
        Path | None,
        typer.Option("--bags", help="--trials: also write every trial's bag into this folder."),
    ] = None,
    profiles_file: opts.ProfilesFileOpt = None,
    progress: Annotated[bool, typer.Option("--progress/--no-progress")] = True,
) -> None:
    """A closed-loop trial in catworld: render, map, plan, move (greedy pure pursuit).

    One ROS 2 bag per trial, with the plan on /catviz/plan. --trials: the success table."""
    from catviz.console import progress_bar
    from catviz.drive.trial import MAP_SOURCES, TrialConfig, drive_trial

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
    bad = [m for m in names if m not in MAP_SOURCES]
    if bad:
        raise CatvizError(f"--map(s) {', '.join(bad)}: choose from {', '.join(MAP_SOURCES)}")
    # Names first, before the model loads or a bar starts.
    from catviz.profiles import DEFAULT_PROFILES_PATH, load_profiles
    from catviz.synth.scenes import check_scene_name

    known = load_profiles(profiles_file or DEFAULT_PROFILES_PATH)
    wanted = [p.strip() for p in profiles.split(",")] if trials else [profile]
    unknown = [p for p in wanted if p not in known]
    if unknown:
        raise CatvizError(f"--profile(s) {', '.join(unknown)}: not in {', '.join(known)}")
    for name in [s.strip() for s in scenes.split(",") if s.strip()] if trials and scenes else []:
        check_scene_name(name)
    if not trials:
        check_scene_name(scene)
    from rich.console import Console

    from catviz.console import RENDERER_STATUS
    from catviz.synth.renderer import compile_renderer

    with Console(stderr=True).status(RENDERER_STATUS):
        compile_renderer()
    runner = None
    if any(m != "gt" for m in names):
        from catviz.cat.inference import CATRunner

        checkpoint = checkpoint or trained_checkpoint()
        if checkpoint is None:
            raise CatvizError("--map cat/prior needs a model: pass --checkpoint FOLDER")
        runner = CATRunner.from_checkpoint(checkpoint)
        opts.use_profiles_file(runner, profiles_file)
    if trials:
        from catviz.drive.trials import run_trials
        from catviz.synth import HELD_OUT_SCENE, TRAIN_SCENES

        chosen = (
            [s.strip() for s in scenes.split(",") if s.strip()]
            if scenes
            else [*TRAIN_SCENES, HELD_OUT_SCENE]
        )
        table = run_trials(
            chosen,
            seed,
            [p.strip() for p in profiles.split(",")],
            names,
            starts,
            out,
            runner,
            timeout_s=timeout,
            rate_hz=rate,
            bags=bags,
            profiles_file=profiles_file,
        )
        print(table.markdown())
        print(f"wrote {out}/trials.md (.csv, .json) and trials-runs.json")
        return
    config = TrialConfig(scene, seed, profile, map_source, rate, timeout, start_y, start_back)
    with progress_bar(enabled=progress) as bar:
        task = bar.add_task(f"drive {config.name}", total=round(timeout * rate))
        result = drive_trial(
            config,
            out,
            runner,
            progress=lambda done, total: bar.update(task, completed=done),
            profiles_file=profiles_file,
        )
    print(
        f"{config.name}: {result.outcome} after {result.time_s:.1f} s, "
        f"{result.distance_m:.1f} m driven, {result.crossing_steps} of {result.steps} "
        "planned arcs crossed ground the map masks"
    )
    print(
        f"wrote {result.bag}; replay it with: catviz replay {result.bag} --plan "
        f"--profiles {profile}"
    )
