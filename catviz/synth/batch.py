"""A batch of catworld recordings and the contact sheet: what ``catviz synth`` runs
(:func:`render_batch`, from a :class:`SynthRequest`).

Selection: ``--scene`` and ``--robot`` together name one run (any of the four robot
profiles); only one of them selects the bundled runs that match; ``--all`` selects every
bundled run. ``--split train|val|test`` selects a seed split instead
(:func:`catviz.catalog.split_runs`: ``--seeds`` seeds of every scene type, wheeled and legged,
named ``<scene>-s<seed>_<robot>``, plus a ``split.json`` manifest). Several runs are
rendered in parallel (``--jobs``, one process each).
"""

from __future__ import annotations

import json
import multiprocessing
import queue
import time
from concurrent.futures import Future, ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from rich.console import Console
from rich.progress import Progress, TaskID

from catviz.catalog import (
    BUNDLED_RUNS,
    DEFAULT_SPLIT_SEEDS,
    HELD_OUT_SCENE,
    SCENE_NAMES,
    SPLIT_NAMES,
    TRAIN_SCENES,
    default_split_dir,
    split_runs,
)
from catviz.core.console import RENDERER_STATUS, progress_bar
from catviz.core.errors import CatvizError
from catviz.core.paths import check_output_dir
from catviz.profiles import PROFILE_NAMES
from catviz.synth import DEFAULT_DURATION_S, DEFAULT_RATE_HZ, DEFAULT_SEED

if TYPE_CHECKING:  # the recorder imports rosbags and OpenCV: only load it to record
    from catviz.synth.recorder import RunConfig


def select_runs(scene: str | None, robot: str | None, all_: bool) -> list[tuple[str, str]]:
    """(scene, robot) pairs to record; raises CatvizError naming the valid choices."""
    if scene is not None and scene not in SCENE_NAMES:
        raise CatvizError(f"unknown scene {scene!r}; choose one of: {', '.join(SCENE_NAMES)}")
    if robot is not None and robot not in PROFILE_NAMES:
        raise CatvizError(f"unknown robot {robot!r}; choose one of: {', '.join(PROFILE_NAMES)}")
    if all_ and (scene or robot):
        raise CatvizError("--all records every bundled run; leave out --scene and --robot")
    if scene and robot:
        return [(scene, robot)]
    if all_ or scene or robot:
        return [
            (r.scene, r.robot)
            for r in BUNDLED_RUNS
            if scene in (None, r.scene) and robot in (None, r.robot)
        ]
    return []


def split_configs(
    split: str, n_seeds: int, duration: float, rate: float, frames: int | None
) -> list[RunConfig]:
    """The RunConfigs of a seed split (raises CatvizError for a bad split or count)."""
    from catviz.synth.recorder import RunConfig

    if split not in SPLIT_NAMES:
        raise CatvizError(f"unknown --split {split!r}; choose one of: {', '.join(SPLIT_NAMES)}")
    if not 1 <= n_seeds < 1000:
        raise CatvizError("--seeds must be between 1 and 999")
    return [
        RunConfig(r.scene, r.robot, r.seed, duration, rate, frames, split=r.split)
        for r in split_runs(split, n_seeds)
    ]


def write_manifest(out: Path, split: str, configs: list[RunConfig]) -> Path:
    """``split.json`` beside a split's runs: which scene types, seeds and runs it holds."""
    doc = {
        "split": split,
        "train_scenes": list(TRAIN_SCENES),
        "held_out_scene": HELD_OUT_SCENE,
        "scenes": sorted({c.scene for c in configs}),
        "seeds": sorted({c.seed for c in configs}),
        "runs": [
            {
                "name": c.name,
                "scene": c.scene,
                "seed": c.seed,
                "robot": c.robot,
                "frames": c.n_frames,
            }
            for c in configs
        ],
    }
    out.mkdir(parents=True, exist_ok=True)
    path = out / "split.json"
    path.write_text(json.dumps(doc, indent=1) + "\n")
    return path


@dataclass(frozen=True)
class SynthRequest:
    """What ``catviz synth`` renders (its flags; checked once, when made). ``out`` None:
    recordings/, or the split's cache folder with ``split``; ``duration`` seconds,
    ``rate`` Hz, ``frames`` a cap on camera frames, ``jobs`` worker processes."""

    scene: str | None = None
    robot: str | None = None
    all_: bool = False
    out: Path | None = None
    seed: int = DEFAULT_SEED
    preview: Path | None = None
    duration: float = DEFAULT_DURATION_S
    rate: float = DEFAULT_RATE_HZ
    frames: int | None = None
    jobs: int = 2
    split: str | None = None
    seeds: int = DEFAULT_SPLIT_SEEDS

    def __post_init__(self) -> None:
        if self.split is not None and (self.scene or self.robot or self.all_):
            raise CatvizError(
                "--self.split renders a whole seed split; leave out --scene, --robot, --all"
            )
        if self.duration <= 0 or not 0 < self.rate <= 60:
            raise CatvizError("--duration must be > 0 s and --rate in (0, 60] Hz")
        if self.frames is not None and self.frames < 1:
            raise CatvizError("--frames must be at least 1")
        if self.jobs < 1:
            raise CatvizError("--jobs must be at least 1")


def render_batch(req: SynthRequest) -> None:
    """Render the runs ``req`` selects (in ``req.jobs`` processes, with progress bars) and
    the contact sheet, then print what was written, with sizes and times."""
    from catviz.synth.recorder import RunConfig

    split, seed, preview, jobs = req.split, req.seed, req.preview, req.jobs
    out = req.out
    if split is not None:
        configs = split_configs(split, req.seeds, req.duration, req.rate, req.frames)
        if out is None:
            out = default_split_dir(split)
    else:
        configs = [
            RunConfig(s, r, seed, req.duration, req.rate, req.frames)
            for s, r in select_runs(req.scene, req.robot, req.all_)
        ]
    if not configs and preview is None:
        raise CatvizError(
            "nothing to do: pass --scene/--robot, --all, --split or --preview FILE.png"
        )
    out = Path("recordings") if out is None else out
    if configs:
        check_output_dir(out, "--out")  # a file, a device or an unwritable place: one line
    console = Console()
    if configs:
        from catviz.synth.renderer import compile_renderer

        # before the workers start: they then load it from the cache instead of each
        # compiling their own
        with console.status(RENDERER_STATUS):
            compile_renderer()
    results: list[tuple[str, float]] = []
    t_start = time.perf_counter()
    with progress_bar(console) as bar:
        if configs:
            results = _record_all(configs, out, jobs, bar)
            if split is not None:
                write_manifest(out, split, configs)
        if preview is not None:
            from catviz.synth.preview import write_preview

            task = bar.add_task(f"contact sheet {preview}", total=len(SCENE_NAMES))
            write_preview(preview, seed, on_row=lambda _name: bar.advance(task))
    for path, seconds in results:
        console.print(f"wrote {path}  ({_folder_mb(Path(path)):.2f} MB, {seconds:.0f} s)")
    if results:
        total = sum(_folder_mb(Path(p)) for p, _ in results)
        console.print(
            f"{len(results)} recording(s), {total:.1f} MB, "
            f"{time.perf_counter() - t_start:.0f} s in all"
        )
    if preview is not None:
        console.print(f"wrote {preview}")


def _record_one(config: RunConfig, out: Path, updates: queue.Queue | None) -> tuple[str, float]:
    """Worker: record one run, report progress on ``updates``; returns (path, seconds)."""
    from catviz.synth.recorder import record

    t0 = time.perf_counter()

    def progress(done: int, total: int) -> None:
        if updates is not None:
            updates.put((config.name, done, total))

    path = record(config, out, progress)
    return str(path), time.perf_counter() - t0


def _folder_mb(path: Path) -> float:
    return sum(f.stat().st_size for f in path.rglob("*") if f.is_file()) / 1e6


def _record_all(
    configs: list[RunConfig], out: Path, jobs: int, bar: Progress
) -> list[tuple[str, float]]:
    """Record runs one by one, or in ``jobs`` worker processes with live progress bars."""
    tasks = {c.name: bar.add_task(c.name, total=None) for c in configs}
    if jobs == 1 or len(configs) == 1:
        return [_record_inline(c, out, bar, tasks[c.name]) for c in configs]
    # "spawn": workers start clean instead of forking a process that runs rich's thread.
    ctx = multiprocessing.get_context("spawn")
    with (
        ctx.Manager() as manager,
        ProcessPoolExecutor(min(jobs, len(configs)), ctx, initializer=_one_render_thread) as pool,
    ):
        updates = manager.Queue()
        futures: list[Future] = [pool.submit(_record_one, c, out, updates) for c in configs]
        while not all(f.done() for f in futures):
            try:
                name, done, total = updates.get(timeout=0.2)
                bar.update(tasks[name], completed=done, total=total)
            except queue.Empty:
                pass
        return [f.result() for f in futures]  # re-raises a worker's error here


def _one_render_thread() -> None:
    """Worker start: the renderer renders on one thread; the workers share the cores."""
    import numba

    numba.set_num_threads(1)


def _record_inline(config: RunConfig, out: Path, bar: Progress, task: TaskID) -> tuple[str, float]:
    from catviz.synth.recorder import record

    t0 = time.perf_counter()
    path = record(config, out, lambda done, total: bar.update(task, completed=done, total=total))
    return str(path), time.perf_counter() - t0
