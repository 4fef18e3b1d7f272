"""Robot profiles' traversability vectors as a table of bars (``catviz profiles show``,
and the lines ``catviz profiles derive`` prints). The command hands its flags over as a
:class:`ShowRequest` to :func:`show_profiles`."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from catviz.core.errors import CatvizError
from catviz.core.terrain import TERRAIN_NAMES
from catviz.profiles import DEFAULT_PROFILES_PATH, load_profiles

BAR_CELLS = 10  # a full bar: score 1.0


@dataclass(frozen=True, kw_only=True)
class ShowRequest:
    """``catviz profiles show``'s flags: the profiles file (None: the shipped one) and
    ``diff``, two profile names to put side by side with their difference (checked
    against the file by :func:`vector_table`)."""

    profiles_file: Path | None = None
    diff: tuple[str, str] | None = None


def show_profiles(req: ShowRequest) -> None:
    """``catviz profiles show``: print the vectors' table (:func:`vector_table`)."""
    from rich.console import Console

    Console().print(vector_table(req.profiles_file or DEFAULT_PROFILES_PATH, req.diff))


def bar(value: float) -> str:
    """The score and a bar of BAR_CELLS cells (eighths for the remainder)."""
    eighths = round(max(0.0, min(1.0, value)) * BAR_CELLS * 8)
    full, part = divmod(eighths, 8)
    return f"{value:.2f} " + "█" * full + ("▏▎▍▌▋▊▉"[part - 1] if part else "")


def vector_table(profiles_file: Path, diff: tuple[str, str] | None = None):
    """A Rich table: one row per terrain class, one column per profile (or A, B, B - A)."""
    from rich.table import Table

    profiles = load_profiles(profiles_file)
    if diff is not None:
        unknown = [p for p in diff if p not in profiles]
        if unknown:
            raise CatvizError(
                f"--diff {', '.join(unknown)}: not in {profiles_file} (it has "
                f"{', '.join(profiles)})"
            )
        names = list(diff)
    else:
        names = list(profiles)
    table = Table(title=f"traversability vectors ({profiles_file.name})")
    table.add_column("class")
    for name in names:
        table.add_column(name, no_wrap=True)
    if diff is not None:
        table.add_column(f"{diff[1]} − {diff[0]}", justify="right")
    for i, cls in enumerate(TERRAIN_NAMES):
        values = [float(profiles[n].traversability[i]) for n in names]
        row = [cls, *(bar(v) for v in values)]
        if diff is not None:
            d = values[1] - values[0]
            row.append(f"[{'green' if d > 0 else 'red' if d < 0 else 'dim'}]{d:+.2f}[/]")
        table.add_row(*row)
    return table
