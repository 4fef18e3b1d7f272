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

from catviz.drive.trial import TrialConfig, TrialResult, drive_trial
from catviz.eval.tables import Table, write_json, write_table
from catviz.provenance import command_line, git_commit

OUTCOMES = ("success", "hazard", "stuck", "timeout", "left scene")
MAP_LABELS = {"cat": "CAT", "prior": "semantic prior", "gt": "ground truth"}
START_Y_M = 0.6  # starts are drawn uniformly in [-0.6, 0.6] m to the left of (0, 0)


def start_offsets(n: int, seed: int) -> list[float]:
    """``n`` seeded lateral start offsets (m), the same for every scene, profile and map."""
    rng = np.random.default_rng([seed, 77])
    return [round(float(v), 2) for v in rng.uniform(-START_Y_M, START_Y_M, n)]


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
    for scene in scenes:
        for profile in profiles:
            for m in maps:
                for y in start_offsets(starts, seed):
                    config = TrialConfig(scene, seed, profile, m, rate_hz, timeout_s, y)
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
