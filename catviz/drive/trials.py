"""``catviz drive --trials``: closed-loop success per scene, profile and map on
catworld's held-out layouts, with 95 % Wilson intervals and the failure reasons.

An **arm** is a planner driving on a map (:class:`Arm`): by default the grid planner on
the ground truth (its ceiling), the CAT model, the uniform-capability model (the same
checkpoint with every vector all ones), the semantic prior and the constant map, and the
paper's greedy pursuit on the ground truth. Every arm drives the same **starts**: per
scene type, ``layouts`` held-out layout seeds (3000 + k) and ``starts`` per layout, each
a seeded lateral offset, heading and distance before the course (:func:`trial_starts`),
the same for every profile and arm. So each cell of the table is a paired comparison.

One job per trial (:func:`run_trial_job`), here or on Ray (``--workers``); each writes
its record, ``runs/<trial>-<key>.json``, as soon as it ends. ``key`` digests everything
the outcome depends on: the trial's settings, :data:`TRIALS_VERSION`, its profile
(:func:`profile_digest`), and for model maps the checkpoint's files, for the constant
map its array. A rerun of the same command skips every trial whose record is there, or
in the earlier run's ``trials-runs.json`` (an interrupted run resumes; a checkout without
``runs/`` reuses the committed records); a new checkpoint reruns only the model maps'
trials. ``trials.md``, ``trials.csv`` and ``trials.json`` are then written from the
records, with ``trials-runs.json`` (every trial, the command, the commit and the
digests).
"""

from __future__ import annotations

import json
import math
import os
import time
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from catviz.core.atomic import atomic_write_text, output_set, recover_output_set
from catviz.core.errors import CatvizError
from catviz.core.hashing import inputs_digest
from catviz.core.provenance import command_line, git_commit, portable_path
from catviz.drive.trial import (
    MAP_SOURCES,
    MODEL_MAPS,
    PLANNERS,
    MapSources,
    TrialConfig,
    TrialResult,
    drive_trial,
    footprint_on_hazard,
    goal_x,
    route_exists,
)
from catviz.eval.tables import Table, write_json
from catviz.profiles import ProfileSet, RobotProfile
from catviz.synth.scenes import build_scene

# Bump when a change to the drive, the planners or the scenes changes trial outcomes:
# records written under another version are not reused.
TRIALS_VERSION = 3
TRIALS_SET = "trials"  # trials.md/.csv/.json + trials-runs.json: <out>/trials.manifest.json
RAY_WORKER_NICENESS = "RAY_worker_niceness"  # Ray's setting, read by the raylet it starts
OUTCOMES = ("success", "hazard", "stuck", "timeout", "left scene")
MAP_LABELS = {
    "gt": "ground truth",
    "cat": "CAT",
    "uniform": "uniform capability",
    "prior": "semantic prior",
    "constant": "constant map",
}
Z95 = 1.959963984540054  # the normal quantile of a two-sided 95 % interval
START_Y_M = 0.6  # lateral start offsets are drawn in [-0.6, 0.6] m
START_YAW_DEG = 10.0  # start headings are drawn in [-10, 10] degrees of +x
START_TRIES = 20  # redraws of a start that leaves some profile no way to the goal
# How far before the course's start (m) the robot starts: the furthest of these from
# which every profile stands on ground it can traverse and has a way to the goal. The
# routes start ~1 m before the first obstacle; from further back the planner sees it,
# and the ground around it, coming.
START_BACKS_M = (3.0, 2.0, 1.0, 0.0)
# The targets of the issue that asked for the table: CAT within 10 points of the ground
# truth per profile, and 20 points above uniform capability on the courses where the
# profiles' ground truth differs (every catworld course: two legged-only obstacles).
TARGET_CAT_VS_GT = -10.0
TARGET_CAT_VS_UNIFORM = 20.0


@dataclass(frozen=True)
class Arm:
    """A planner (:data:`~catviz.drive.trial.PLANNERS`) on a map
    (:data:`~catviz.drive.trial.MAP_SOURCES`)."""

    planner: str
    map_source: str

    @property
    def label(self) -> str:
        name = MAP_LABELS[self.map_source]
        return name if self.planner == "grid" else f"{name} ({self.planner})"


@dataclass(frozen=True)
class Start:
    """Where a trial starts: ``back_m`` before the course's start (x = -back_m),
    ``y_m`` to the left, heading ``yaw_deg`` from +x."""

    y_m: float
    back_m: float
    yaw_deg: float


@dataclass(frozen=True)
class TrialJob:
    """One trial for :func:`run_trial_job` (pickles for Ray): its settings, what its map
    needs (paths, or None), where its record goes and the key it is filed under."""

    config: TrialConfig
    record: str
    key: str
    checkpoint: str | None = None
    constant_map: str | None = None
    profiles_file: str | None = None
    bags: str | None = None


def wilson(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    """The Wilson score interval (low, high) of a success rate of ``k`` in ``n``
    (proportions; (0, 1) when n = 0): it stays inside [0, 1] and keeps its coverage at
    0 / n and n / n, where the normal interval collapses to a point."""
    if n == 0:
        return 0.0, 1.0
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return max(0.0, centre - half), min(1.0, centre + half)


def trial_starts(
    scene_name: str, seed: int, n: int, profiles: Sequence[RobotProfile]
) -> list[Start]:
    """``n`` seeded starts on one layout, each one every profile can drive from: on
    ground it can traverse and with a way to the goal by the ground truth
    (:func:`~catviz.drive.trial.route_exists`; forest-trail's root ridge, which no wheel
    crosses, may lie behind the course's start). The furthest back of
    :data:`START_BACKS_M` that works for the drawn offset; an offset that works at none
    is drawn again (:data:`START_TRIES` times at most)."""
    scene = build_scene(scene_name, seed)
    goal = goal_x(scene)
    rng = np.random.default_rng([seed, 77])
    starts: list[Start] = []
    for _ in range(n):
        for _ in range(START_TRIES):
            y = round(float(rng.uniform(-START_Y_M, START_Y_M)), 2)
            yaw = round(float(rng.uniform(-START_YAW_DEG, START_YAW_DEG)), 1)
            back = next(
                (
                    b
                    for b in START_BACKS_M
                    if all(
                        not footprint_on_hazard(scene, p, -b, y, math.radians(yaw))
                        and route_exists(scene, p, -b, y, goal)
                        for p in profiles
                    )
                ),
                None,
            )
            if back is not None:
                starts.append(Start(y, back, yaw))
                break
        else:
            raise CatvizError(
                f"{scene_name} seed {seed}: no start in {START_TRIES} draws leaves every "
                "profile a way to the goal; leave this layout out (--seed/--layouts)"
            )
    return starts


def default_arms(maps: Sequence[str], planner: str, pursuit_maps: Sequence[str]) -> list[Arm]:
    """``planner`` on each of ``maps``, then the paper's pursuit on ``pursuit_maps``
    (those it does not already drive)."""
    for m in [*maps, *pursuit_maps]:
        if m not in MAP_SOURCES:
            raise CatvizError(f"--maps {m}: choose from {', '.join(MAP_SOURCES)}")
    if planner not in PLANNERS:
        raise CatvizError(f"--planner {planner}: choose from {', '.join(PLANNERS)}")
    arms = [Arm(planner, m) for m in maps]
    return arms + [Arm("pursuit", m) for m in pursuit_maps if Arm("pursuit", m) not in arms]


STARTS_FILE = "starts.json"


class StartsCache:
    """:func:`trial_starts` kept in a JSON file beside the table (``starts.json``):
    finding them builds every layout, a minute or more, which a rerun (on a new
    checkpoint, or resuming) skips. ``stamp`` names what they depend on (the trials
    version, the profiles file and which profiles); another stamp starts afresh."""

    def __init__(self, path: Path, stamp: str) -> None:
        self.path, self.stamp = path, stamp
        try:
            kept = json.loads(path.read_text())
        except (OSError, ValueError):
            kept = {}
        ok = isinstance(kept, dict) and kept.get("stamp") == stamp
        self.entries: dict[str, list[dict]] = kept.get("starts", {}) if ok else {}
        self.changed = False

    def get(self, scene: str, seed: int, n: int, profiles: Sequence[RobotProfile]) -> list[Start]:
        key = f"{scene}/{seed}/{n}"
        if key not in self.entries:
            self.entries[key] = [asdict(s) for s in trial_starts(scene, seed, n, profiles)]
            self.changed = True
        return [Start(**d) for d in self.entries[key]]

    def save(self) -> None:
        if self.changed:
            write_json({"stamp": self.stamp, "starts": self.entries}, self.path)


# --------------------------------------------------------------------------- running


_SOURCES: dict[tuple[str | None, str | None, str | None], MapSources] = {}
_PROFILE_SETS: dict[str, ProfileSet] = {}  # per process, by --profiles-file: read once


def _sources(job: TrialJob) -> MapSources:
    """What the job's map needs, loaded once per process (Ray reuses its workers)."""
    key = (job.checkpoint, job.constant_map, job.profiles_file)
    sources = _SOURCES.setdefault(key, MapSources())
    m = job.config.map_source
    if sources.profiles is None:
        file = None if job.profiles_file is None else Path(job.profiles_file)
        if str(file) not in _PROFILE_SETS:
            _PROFILE_SETS[str(file)] = ProfileSet.load(file)
        sources.profiles = _PROFILE_SETS[str(file)]
    if m in ("cat", "prior") and sources.runner is None:
        from catviz.cat.inference import CATRunner

        assert job.checkpoint is not None
        sources.runner = CATRunner.from_checkpoint(job.checkpoint, profiles=sources.profiles)
    if m == "uniform" and sources.uniform is None:
        from catviz.drive.trial import uniform_runner

        assert job.checkpoint is not None
        sources.uniform = uniform_runner(Path(job.checkpoint), sources.profiles)
    if m == "constant" and sources.constant is None:
        assert job.constant_map is not None
        sources.constant = load_constant(Path(job.constant_map))
    return sources


def load_constant(path: Path) -> np.ndarray:
    """The constant map: an (N, N) float ``.npy`` (no pickle) on the (T + 1) / 2 scale,
    e.g. ``catviz eval``'s ``constant_map.npy``."""
    try:
        values = np.load(path, allow_pickle=False)
    except (OSError, ValueError) as exc:
        raise CatvizError(f"--constant-map {path}: cannot read it as a .npy ({exc})") from None
    if values.ndim != 2 or values.shape[0] != values.shape[1] or not np.isfinite(values).all():
        raise CatvizError(
            f"--constant-map {path}: needs a finite square 2-D array, got shape {values.shape}"
        )
    return values.astype(np.float32)


def run_trial_job(job: TrialJob) -> dict:
    """Drive one trial and write its record (atomically); returns the record. The model
    runs on one thread, so outcomes do not depend on ``--workers``."""
    import torch

    torch.set_num_threads(1)
    t0, c0 = time.perf_counter(), time.process_time()
    sources = _sources(job)
    result = drive_trial(
        job.config,
        None if job.bags is None else Path(job.bags),
        sources,
        profiles=sources.profiles,
    )
    record = {
        "key": job.key,
        **result.to_dict(),
        "wall_s": round(time.perf_counter() - t0, 2),
        "cpu_s": round(time.process_time() - c0, 2),
    }
    atomic_write_text(Path(job.record), json.dumps(record, indent=1) + "\n")
    return record


def read_record(path: Path, key: str) -> dict | None:
    """A kept record of the trial filed under ``key``, or None (missing, unreadable or
    another key: then the trial runs again)."""
    try:
        record = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return record if isinstance(record, dict) and record.get("key") == key else None


def previous_records(path: Path) -> dict[str, dict]:
    """The records of an earlier run's ``trials-runs.json`` by key ({} when there is
    none): what a fresh checkout has, where ``runs/`` (not committed) is missing."""
    try:
        trials = json.loads(path.read_text()).get("trials", [])
    except (OSError, ValueError, AttributeError):
        return {}
    return {r["key"]: r for r in trials if isinstance(r, dict) and isinstance(r.get("key"), str)}


def run_trials(
    scenes: Sequence[str],
    seed: int,
    layouts: int,
    starts: int,
    profiles: Sequence[str],
    arms: Sequence[Arm],
    out: Path,
    *,
    checkpoint: Path | None,
    constant_map: Path | None,
    timeout_s: float,
    rate_hz: float,
    map_every: int | None = None,
    geometry: bool = True,
    bags: Path | None = None,
    profiles_file: Path | None = None,
    workers: int = 1,
    ray_address: str | None = None,
    resume: bool = True,
    progress: bool = True,
    log: Callable[[str], None] = print,
    profile_set: ProfileSet | None = None,
) -> list[Table]:
    """Every trial of ``scenes`` x layouts ``seed .. seed + layouts - 1`` x ``starts``
    x ``profiles`` x ``arms`` (kept records reused when ``resume``); writes
    ``out/trials.md|csv|json``, ``out/trials-runs.json`` and ``out/runs/``. Returns the
    tables. ``profile_set``: ``profiles_file`` already read (the command's); trials run
    here use it, a Ray worker reads the file once."""
    from catviz.jobs.fanout import fan_out

    known = profile_set if profile_set is not None else ProfileSet.load(profiles_file)
    _PROFILE_SETS[str(profiles_file)] = known
    maps = {a.map_source for a in arms}
    if maps & set(MODEL_MAPS) and checkpoint is None:
        raise CatvizError(
            f"--maps {', '.join(sorted(maps & set(MODEL_MAPS)))} need a model: --checkpoint"
        )
    if "constant" in maps and constant_map is None:
        raise CatvizError("--maps constant needs --constant-map FILE.npy")
    digests: dict = {
        "profiles": {p: profile_digest(known[p]) for p in profiles},
        "checkpoint": inputs_digest(read=[checkpoint], stamped=[], text="")
        if checkpoint is not None and maps & set(MODEL_MAPS)
        else None,
        "constant_map": inputs_digest(read=[constant_map], stamped=[], text="")
        if constant_map is not None and "constant" in maps
        else None,
    }
    runs_dir = out / "runs"
    runs_dir.mkdir(parents=True, exist_ok=True)
    cache = StartsCache(out / STARTS_FILE, json.dumps([TRIALS_VERSION, digests["profiles"]]))
    jobs: list[TrialJob] = []
    # Layout by layout across the scene types: an interrupted run has driven every arm on
    # the same few layouts of each scene type, a table of its own (and what a rerun adds).
    for layout in range(seed, seed + layouts):
        for scene in scenes:
            for start in cache.get(scene, layout, starts, [known[p] for p in profiles]):
                for profile in profiles:
                    for arm in arms:
                        config = TrialConfig(
                            scene,
                            layout,
                            profile,
                            arm.map_source,
                            rate_hz,
                            timeout_s,
                            start.y_m,
                            start.back_m,
                            arm.planner,
                            map_every,
                            start.yaw_deg,
                            geometry,
                        )
                        jobs.append(
                            _job(
                                config,
                                digests,
                                checkpoint,
                                constant_map,
                                profiles_file,
                                bags,
                                runs_dir,
                            )
                        )
    cache.save()
    records: dict[int, dict] = {}
    if resume:
        recover_output_set(out, TRIALS_SET)  # a commit a kill cut short is finished first
        previous = previous_records(out / "trials-runs.json")
        for i, job in enumerate(jobs):
            kept = read_record(Path(job.record), job.key) or previous.get(job.key)
            if kept is not None:
                records[i] = kept
    todo = [i for i in range(len(jobs)) if i not in records]
    log(f"{len(jobs)} trials: {len(records)} kept from {runs_dir}, {len(todo)} to drive")
    t0 = time.perf_counter()
    if todo:
        # Ray starts its workers 15 nicer than the raylet (its worker_niceness): under a
        # `nice -n 10` on a machine others keep busy they got ~1 % of a core each, and a
        # trial took 100x its CPU time. The trials keep the niceness they were started
        # with instead. (A value the user set is kept.)
        os.environ.setdefault(RAY_WORKER_NICENESS, "0")
        done, _ = fan_out(
            run_trial_job,
            [jobs[i] for i in todo],
            [jobs[i].config.name for i in todo],
            workers=workers,
            address=ray_address,
            what="trials",
            progress=progress,
            log=log,
        )
        records |= dict(zip(todo, done, strict=True))
        log(f"drove {len(todo)} trials in {(time.perf_counter() - t0) / 60:.1f} min")
    results = [TrialResult.from_dict(records[i]) for i in range(len(jobs))]
    tables = trials_tables(results, list(arms), list(profiles))
    # the tables and trials-runs.json land together or not at all (the records in runs/
    # are the resumable journal, each its own atomic file)
    with output_set(out, TRIALS_SET) as staged:
        write_tables(tables, results, staged)
        write_json(
            {
                "command": command_line(),
                "commit": git_commit(),
                "trials_version": TRIALS_VERSION,
                "checkpoint": None if checkpoint is None else portable_path(checkpoint),
                "digests": digests,
                "workers": workers,
                "driven": len(todo),
                "drive_s": round(time.perf_counter() - t0, 1),
                "cpu_s": round(sum(float(r.get("cpu_s", 0.0)) for r in records.values()), 1),
                "trials": [records[i] for i in range(len(jobs))],
            },
            staged / "trials-runs.json",
        )
    return tables


def profile_digest(profile: RobotProfile) -> str:
    """Hex digest of what a trial's outcome reads of its profile: every field but the
    description (geometry, limits, vector, camera mount, planner settings). Not the
    profiles file's: a profile added to it leaves the other profiles' records valid."""
    fields = asdict(profile)
    fields.pop("description")
    text = json.dumps(fields, sort_keys=True, default=lambda v: np.asarray(v).tolist())
    return inputs_digest(read=[], stamped=[], text=text)[:16]


def _job(
    config: TrialConfig,
    digests: dict,
    checkpoint: Path | None,
    constant_map: Path | None,
    profiles_file: Path | None,
    bags: Path | None,
    runs_dir: Path,
) -> TrialJob:
    """The job of one trial, its key digesting what its outcome depends on."""
    m = config.map_source
    depends = {
        "config": asdict(config),
        "version": TRIALS_VERSION,
        "profile": digests["profiles"][config.profile],
        "checkpoint": digests["checkpoint"] if m in MODEL_MAPS else None,
        "constant_map": digests["constant_map"] if m == "constant" else None,
    }
    key = inputs_digest(read=[], stamped=[], text=json.dumps(depends, sort_keys=True))[:16]
    return TrialJob(
        config,
        str(runs_dir / f"{config.name}-{key}.json"),
        key,
        str(checkpoint) if checkpoint is not None and m in MODEL_MAPS else None,
        str(constant_map) if constant_map is not None and m == "constant" else None,
        None if profiles_file is None else str(profiles_file),
        None if bags is None else str(bags),
    )


# --------------------------------------------------------------------------- tables


@dataclass(frozen=True)
class Cell:
    """Successes of some trials, with the 95 % Wilson interval and failure counts."""

    successes: int
    trials: int
    failures: dict[str, int]

    @property
    def rate(self) -> float:
        return self.successes / self.trials if self.trials else float("nan")

    @property
    def interval(self) -> tuple[float, float]:
        return wilson(self.successes, self.trials)

    def text(self, reasons: bool = False) -> str:
        """E.g. ``90 % [60-98] 9/10`` (with ``reasons``: ``(hazard 1)`` after it)."""
        if not self.trials:
            return "–"
        lo, hi = self.interval
        out = f"{self.rate:.0%} [{lo:.0%}–{hi:.0%}] {self.successes}/{self.trials}"
        fails = ", ".join(f"{o} {self.failures[o]}" for o in OUTCOMES[1:] if self.failures.get(o))
        return out + (f" ({fails})" if reasons and fails else "")

    def to_json(self) -> dict:
        lo, hi = self.interval
        return {
            "successes": self.successes,
            "trials": self.trials,
            "rate": self.rate,
            "wilson95": [lo, hi],
            "failures": self.failures,
        }


def cell(results: Sequence[TrialResult]) -> Cell:
    counts = Counter(r.outcome for r in results)
    return Cell(counts["success"], len(results), {o: counts[o] for o in OUTCOMES[1:]})


def _arm_of(r: TrialResult) -> Arm:
    return Arm(r.config.planner, r.config.map_source)


def trials_tables(
    results: Sequence[TrialResult], arms: Sequence[Arm], profiles: Sequence[str]
) -> list[Table]:
    """The summary (arm x profile), the targets, and the breakdown (scene x profile x
    arm, with failure reasons)."""
    by: dict[tuple, list[TrialResult]] = {}
    for r in results:
        for key in (
            (_arm_of(r), r.config.profile),
            (_arm_of(r), "all"),
            (_arm_of(r), r.config.scene, r.config.profile),
        ):
            by.setdefault(key, []).append(r)
    scenes = sorted({r.config.scene for r in results})
    layouts = {(r.config.scene, r.config.seed) for r in results}
    starts = {
        (c.scene, c.seed, c.start_y_m, c.start_back_m, c.start_yaw_deg)
        for c in (r.config for r in results)
    }
    summary = Table(
        "trials",
        "Closed-loop success on held-out catworld layouts, by map and profile "
        "(95 % Wilson intervals)",
        ["Planner: map", *profiles, "all"],
        [
            [
                arm.label,
                *(cell(by.get((arm, p), [])).text(reasons=True) for p in profiles),
                cell(by.get((arm, "all"), [])).text(),
            ]
            for arm in arms
        ],
        [
            f"{len(results)} trials: {len(scenes)} scene types, {len(layouts)} held-out "
            f"layouts, {len(starts)} starts; every arm and profile drives the same starts.",
            "Failure reasons in brackets: hazard = the base stood on ground the profile "
            "cannot traverse by the scene's ground truth; stuck = no path or target for "
            "3 s, or not 0.25 m nearer the goal in 10 s; timeout = goal not reached in time; "
            "left scene = the base drove off the scene's grid.",
            "uniform capability = the same checkpoint with every profile's vector all "
            "ones (only the prototypes tell the profiles apart); semantic prior = the "
            "segmenter x the profile's vector; constant map = the mean training "
            "trajectory mask, one map for every frame and profile.",
            _geometry_note(results),
        ],
    )
    targets = target_table(by, profiles)
    rows: list[list[str | float]] = []
    for scene in scenes:
        for p in profiles:
            rows.append([scene, p, *(cell(by.get((a, scene, p), [])).text(True) for a in arms)])
    breakdown = Table(
        "trials-by-scene",
        "Per scene type and profile (successes with failure reasons)",
        ["Scene", "Profile", *(a.label for a in arms)],
        rows,
    )
    return [summary, targets, breakdown]


def _geometry_note(results: Sequence[TrialResult]) -> str:
    """Whether the grid planner's trials had the geometry layer (the table's footnote)."""
    grid = {r.config.geometry for r in results if r.config.planner == "grid"}
    if grid == {True}:
        return (
            "grid planner: with the geometry layer on every map (steps and slopes from "
            "depth beyond the profile's limits masked; --no-geometry: the map alone)."
        )
    if grid == {False}:
        return "grid planner: the map alone (--no-geometry: no geometry layer)."
    return "grid planner: some trials with the geometry layer, some without."


def target_table(by: dict[tuple, list[TrialResult]], profiles: Sequence[str]) -> Table:
    """CAT - ground truth per profile, CAT - uniform capability pooled over profiles,
    in points, each with its target and whether the measured difference meets it."""
    gt, cat, uni = Arm("grid", "gt"), Arm("grid", "cat"), Arm("grid", "uniform")
    rows: list[list[str | float]] = []

    def row(label: str, a: list[TrialResult], b: list[TrialResult], target: float) -> None:
        if not a or not b:
            return
        diff = round(100 * (cell(a).rate - cell(b).rate), 9)  # 60 % - 40 % is 20 points
        met = "met" if diff >= target else "missed"
        rows.append([label, f"{diff:+.0f}", f"{target:+.0f}", met])

    for p in profiles:
        row(f"CAT - ground truth, {p}", by.get((cat, p), []), by.get((gt, p), []), TARGET_CAT_VS_GT)
    for p in profiles:
        row(
            f"CAT - uniform capability, {p}",
            by.get((cat, p), []),
            by.get((uni, p), []),
            TARGET_CAT_VS_UNIFORM,
        )
    row(
        "CAT - uniform capability, all",
        by.get((cat, "all"), []),
        by.get((uni, "all"), []),
        TARGET_CAT_VS_UNIFORM,
    )
    return Table(
        "trials-targets",
        "Targets (success-rate differences in points, grid planner)",
        ["Difference", "measured", "target", ""],
        rows,
        [
            "Every catworld course has two legged-only obstacles (stairs, kerb, mud or "
            "rocks), so the profiles' ground truth differs on every course: the "
            "uniform-capability target is over all of them, pooled over profiles "
            "(the per-profile rows show where the difference comes from)."
        ],
    )


def write_tables(tables: Sequence[Table], results: Sequence[TrialResult], out: Path) -> None:
    """``trials.md`` (every table), ``trials.json`` (the tables and the cells' numbers)
    and ``trials.csv`` (one row per scene, profile and arm), atomically."""
    atomic_write_text(out / "trials.md", "\n".join(t.markdown() for t in tables))
    cells = {}
    groups: dict[tuple[str, str, str, str], list[TrialResult]] = {}
    for r in results:
        groups.setdefault(
            (r.config.scene, r.config.profile, r.config.planner, r.config.map_source), []
        ).append(r)
    lines = [
        "scene,profile,planner,map,successes,trials,rate,wilson95_low,wilson95_high,"
        + ",".join(o.replace(" ", "_") for o in OUTCOMES[1:])
    ]
    for (scene, profile, planner, m), rs in sorted(groups.items()):
        c = cell(rs)
        cells[f"{scene}/{profile}/{planner}/{m}"] = c.to_json()
        lo, hi = c.interval
        lines.append(
            f"{scene},{profile},{planner},{m},{c.successes},{c.trials},{c.rate:.4f},"
            f"{lo:.4f},{hi:.4f}," + ",".join(str(c.failures[o]) for o in OUTCOMES[1:])
        )
    atomic_write_text(out / "trials.csv", "\n".join(lines) + "\n")
    write_json({"tables": [t.to_json() for t in tables], "cells": cells}, out / "trials.json")
