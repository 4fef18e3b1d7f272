"""``catviz drive --trials``: the paper's real-world table (successes per scenario and
robot, Sec. IV) on catworld's held-out layouts.

For every scene, profile and map (the CAT model, its semantic prior alone, the
ground-truth mask: the greedy planner's own ceiling) the same seeded starts are driven
with :func:`catviz.drive.trial.drive_trial`; the table counts successes / trials and
each failure reason. Every trial's outcome goes into ``trials.json`` with the command.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable
from pathlib import Path

import numpy as np

from catviz.drive.trial import TrialConfig, TrialResult, drive_trial, footprint_on_hazard
from catviz.eval.tables import Table, write_json, write_table
from catviz.profiles import RobotProfile, load_profiles
from catviz.provenance import command_line, git_commit
from catviz.synth.scenes import build_scene

OUTCOMES = ("success", "hazard", "stuck", "timeout", "left scene")
MAP_LABELS = {"cat": "CAT", "prior": "semantic prior", "gt": "ground truth"}
START_Y_M = 0.6  # starts are drawn uniformly in [-0.6, 0.6] m to the left of (0, 0)
# How far before the course's start (m) the robot starts: the furthest of these whose
# starts are all on ground every profile can stand on. The routes start ~1 m before
# the first obstacle; from further back the planner sees it, and the ground around it,
# coming (from x = 0 a wheeled robot has no room left to turn).
START_BACKS_M = (3.0, 2.0, 1.0, 0.0)


def start_offsets(n: int, seed: int) -> list[float]:
    """``n`` seeded lateral start offsets (m), the same for every scene, profile and map."""
    rng = np.random.default_rng([seed, 77])
    return [round(float(v), 2) for v in rng.uniform(-START_Y_M, START_Y_M, n)]


def start_back(
    scene_name: str, seed: int, offsets: list[float], profiles: list[RobotProfile]
) -> float:
    """The first of :data:`START_BACKS_M` at which no start of ``offsets`` stands any of
    ``profiles`` on a hazard (ground truth), else 0."""
    scene = build_scene(scene_name, seed)
    for back in START_BACKS_M:
        if not any(footprint_on_hazard(scene, p, -back, y, 0.0) for p in profiles for y in offsets):
            return back
    return 0.0


def trials_table(results: list[TrialResult], maps: list[str]) -> Table:
    """Rows: scene x profile; per map, successes / trials and the failure reasons."""
    rows: list[list[str | float]] = []
    keys = sorted(
        {(r.config.scene, r.config.profile) for r in results},
        key=lambda k: (k[0], k[1] != "wheeled", k[1]),
    )
    for scene, profile in keys:
        row: list[str | float] = [scene, profile]
        for m in maps:
            mine = [
                r
                for r in results
                if (r.config.scene, r.config.profile, r.config.map_source) == (scene, profile, m)
            ]
            counts = Counter(r.outcome for r in mine)
            fails = ", ".join(f"{o} {counts[o]}" for o in OUTCOMES[1:] if counts[o])
            row.append(f"{counts['success']}/{len(mine)}" + (f" ({fails})" if fails else ""))
        rows.append(row)
    totals: list[str | float] = ["all", "wheeled + legged"]
    for m in maps:
        mine = [r for r in results if r.config.map_source == m]
        totals.append(f"{sum(r.outcome == 'success' for r in mine)}/{len(mine)}")
    rows.append(totals)
    crossing = {m: sum(r.crossing_steps for r in results if r.config.map_source == m) for m in maps}
    steps = {m: sum(r.steps for r in results if r.config.map_source == m) for m in maps}
    notes = [
        "Successes / trials per scene and profile (failure reasons in brackets): "
        "hazard = the base stood on ground the profile cannot traverse by the "
        "scene's ground truth; stuck = no reachable target for 3 s; left scene = drove "
        "off the scene's grid; timeout = goal not reached in time.",
        "Planned arcs crossing ground the map masks (the greedy planner's failure "
        "mode), share of control steps: "
        + ", ".join(f"{MAP_LABELS[m]} {crossing[m] / max(steps[m], 1):.0%}" for m in maps),
    ]
    return Table(
        "trials",
        "Closed-loop trials on held-out catworld layouts (greedy pure pursuit on each map)",
        ["Scene", "Profile", *(MAP_LABELS[m] for m in maps)],
        rows,
        notes,
    )


def run_trials(
    scenes: list[str],
    seed: int,
    profiles: list[str],
    maps: list[str],
    starts: int,
    out: Path,
    runner,
    *,
    timeout_s: float,
    rate_hz: float,
    bags: Path | None,
    profiles_file: Path | None = None,
    log: Callable[[str], None] = print,
) -> Table:
    """Every (scene, profile, map, start) trial; writes ``out/trials.md|csv|json`` and
    ``out/trials-runs.json`` (each trial's outcome, the command and the commit)."""
    results: list[TrialResult] = []
    offsets = start_offsets(starts, seed)
    known = load_profiles(profiles_file)
    for scene in scenes:
        back = start_back(scene, seed, offsets, [known[p] for p in profiles])
        for profile in profiles:
            for m in maps:
                for y in offsets:
                    config = TrialConfig(scene, seed, profile, m, rate_hz, timeout_s, y, back)
                    r = drive_trial(
                        config, bags, runner if m != "gt" else None, profiles_file=profiles_file
                    )
                    log(f"{config.name}: {r.outcome} after {r.time_s:.1f} s")
                    results.append(r)
    table = trials_table(results, maps)
    write_table(table, out)
    write_json(
        {
            "command": command_line(),
            "commit": git_commit(),
            "trials": [r.to_dict() for r in results],
        },
        out / "trials-runs.json",
    )
    return table
