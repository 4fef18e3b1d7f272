"""``catviz drive``: one closed-loop trial per profile, or the trials table, from a
:class:`DriveRequest` (:func:`run_drive`); the trial itself is
:func:`catviz.drive.trial.drive_trial`, the table :func:`catviz.drive.trials.run_trials`."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from catviz.core.assets import trained_checkpoint
from catviz.core.errors import CatvizError
from catviz.core.paths import check_output_dir
from catviz.profiles import ProfileSet

CONSTANT_NAME = "constant_map.npy"


def default_constant_map(checkpoint: Path | None) -> Path | None:
    """The constant map ``catviz eval`` wrote beside the checkpoint's results
    (``results/seed-0/constant_map.npy``), when there is one."""
    if checkpoint is None:
        return None
    path = Path(checkpoint) / "results" / "seed-0" / CONSTANT_NAME
    return path if path.is_file() else None


@dataclass(frozen=True, kw_only=True)
class DriveRequest:
    """``catviz drive``'s flags: comma-separated names as given; ``rate`` Hz, ``timeout``
    s, ``start_y`` / ``start_back`` metres, ``start_yaw`` degrees. The map and planner
    names are checked when it is made; profiles and scenes, against their files, by
    :func:`run_drive` before any model loads."""

    scene: str = "street-kerb"
    seed: int = 3000
    profile: str = "wheeled"
    map_source: str = "cat"
    planner: str = "grid"
    geometry: bool = True
    checkpoint: Path | None = None
    constant_map: Path | None = None
    out: Path = Path("drives")
    rate: float = 5.0
    map_every: int | None = None
    timeout: float = 40.0
    start_y: float = 0.0
    start_back: float = 0.0
    start_yaw: float = 0.0
    rrd: Path | None = None
    trials: bool = False
    scenes: str | None = None
    layouts: int = 10
    profiles: str = "wheeled,legged"
    maps: str = "gt,cat,uniform,prior,constant"
    pursuit_maps: str = "gt"
    starts: int = 1
    resume: bool = True
    bags: Path | None = None
    workers: int = 1
    ray_address: str | None = None
    profiles_file: Path | None = None
    progress: bool = True
    threads: int | None = None

    def __post_init__(self) -> None:
        from catviz.drive.trial import MAP_SOURCES, PLANNERS

        if self.trials and self.scenes is not None and not _names(self.scenes):
            raise CatvizError(
                f"--scenes {self.scenes!r}: no scene named; e.g. --scenes street-kerb"
            )
        if self.trials and not _names(self.profiles):
            raise CatvizError(
                f"--profiles {self.profiles!r}: no profile named; e.g. wheeled,legged"
            )
        if not self.map_names():
            raise CatvizError(
                f"--map(s) {self.maps if self.trials else self.map_source!r}: none named"
            )
        bad = [m for m in [*self.map_names(), *self.pursuit_names()] if m not in MAP_SOURCES]
        if bad:
            raise CatvizError(f"--map(s) {', '.join(bad)}: choose from {', '.join(MAP_SOURCES)}")
        if self.planner not in PLANNERS:
            raise CatvizError(f"--planner {self.planner}: choose from {', '.join(PLANNERS)}")

    def map_names(self) -> list[str]:
        """The maps driven on: ``--maps`` with ``--trials``, else ``--map``."""
        return _names(self.maps if self.trials else self.map_source)

    def pursuit_names(self) -> list[str]:
        """``--trials``: the maps the paper's pursuit also drives."""
        return _names(self.pursuit_maps) if self.trials else []


def _names(text: str) -> list[str]:
    """A comma-separated list's names, blanks dropped."""
    return [n.strip() for n in text.split(",") if n.strip()]


def run_drive(req: DriveRequest) -> None:
    """A closed-loop trial in catworld per profile: render, map, plan, move. One ROS 2 bag
    per trial (the plan on /catviz/plan); with ``req.trials`` the success table with 95 %
    Wilson intervals. Names, scenes and maps are checked before the model loads."""
    checkpoint = req.checkpoint
    constant_map = req.constant_map
    from catviz.core.threads import apply_threads
    from catviz.drive.trial import MODEL_MAPS, TrialConfig

    apply_threads(req.threads)
    check_output_dir(req.out, "--out")
    if req.bags is not None:
        check_output_dir(req.bags, "--bags")
    names, pursuit = req.map_names(), req.pursuit_names()
    # Names first, before the model loads or a bar starts.
    from catviz.synth.scenes import check_scene_name

    known = ProfileSet.load(req.profiles_file)  # the command's one profile set
    wanted = [
        p.strip() for p in (req.profiles if req.trials else req.profile).split(",") if p.strip()
    ]
    unknown = [p for p in wanted if p not in known]
    if unknown:
        raise CatvizError(f"--profile(s) {', '.join(unknown)}: not in {', '.join(known)}")
    for name in (
        [s.strip() for s in req.scenes.split(",") if s.strip()] if req.trials and req.scenes else []
    ):
        check_scene_name(name)
    if not req.trials:
        check_scene_name(req.scene)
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
    if req.trials:
        from catviz.catalog import HELD_OUT_SCENE, TRAIN_SCENES
        from catviz.drive.trials import default_arms, run_trials

        chosen = (
            [s.strip() for s in req.scenes.split(",") if s.strip()]
            if req.scenes
            else [*TRAIN_SCENES, HELD_OUT_SCENE]
        )
        tables = run_trials(
            chosen,
            req.seed,
            req.layouts,
            req.starts,
            wanted,
            default_arms(names, req.planner, pursuit),
            req.out,
            checkpoint=checkpoint,
            constant_map=constant_map,
            timeout_s=req.timeout,
            rate_hz=req.rate,
            map_every=req.map_every,
            geometry=req.geometry,
            bags=req.bags,
            profiles_file=req.profiles_file,
            profile_set=known,
            workers=req.workers,
            ray_address=req.ray_address,
            resume=req.resume,
            progress=req.progress,
        )
        print(tables[0].markdown())
        print(tables[1].markdown())
        print(f"wrote {req.out}/trials.md (.csv, .json), trials-runs.json and runs/")
        return
    from catviz.drive.trial import MapSources, goal_x

    sources = MapSources()
    if req.map_source in ("cat", "prior"):
        from catviz.cat.inference import CATRunner

        assert checkpoint is not None
        sources.runner = CATRunner.from_checkpoint(checkpoint, profiles=known, note=print)
    elif req.map_source == "uniform":
        from catviz.drive.trial import uniform_runner

        assert checkpoint is not None
        sources.uniform = uniform_runner(checkpoint, known)
    elif req.map_source == "constant":
        from catviz.drive.trials import load_constant

        assert constant_map is not None
        sources.constant = load_constant(constant_map)
    view = None
    if req.rrd is not None:
        from catviz.drive.view import RoutesView
        from catviz.synth.scenes import build_scene

        world = build_scene(req.scene, req.seed)
        view = RoutesView(req.rrd, world, [known[p] for p in wanted], goal_x(world))
    for name in wanted:
        config = TrialConfig(
            req.scene,
            req.seed,
            name,
            req.map_source,
            req.rate,
            req.timeout,
            req.start_y,
            req.start_back,
            req.planner,
            req.map_every,
            req.start_yaw,
            req.geometry,
        )
        result = drive_one(config, req.out, sources, known, req.progress, view)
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
        print(f"wrote {view.close()}; render it with: catviz snapshot {req.rrd} --frame N")


def drive_one(config, out: Path, sources, profiles: ProfileSet, progress: bool, view):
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
            profiles=profiles,
            on_step=None if view is None else on_step,
        )
