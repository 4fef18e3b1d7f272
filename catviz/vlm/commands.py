"""``catviz profiles show`` and ``catviz profiles derive``: the options; the work is in
:mod:`catviz.vlm.derive` and :func:`vector_table`."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from catviz.core.errors import CatvizError
from catviz.core.terrain import TERRAIN_NAMES
from catviz.profiles import DEFAULT_PROFILES_PATH, load_profiles

BAR_CELLS = 10  # a full bar: score 1.0

ProfilesFileOpt = Annotated[Path, typer.Option("--profiles-file", help="Robot profiles TOML.")]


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


def show_command(
    profiles_file: ProfilesFileOpt = DEFAULT_PROFILES_PATH,
    diff: Annotated[
        tuple[str, str] | None,
        typer.Option("--diff", help="Two profiles side by side with their difference."),
    ] = None,
) -> None:
    """Every profile's traversability vector side by side, a bar per class."""
    from rich.console import Console

    Console().print(vector_table(profiles_file, diff))


def derive_command(
    profile: Annotated[
        str,
        typer.Option("--profile", help="Profile whose vector to derive (its table must exist)."),
    ],
    recordings: Annotated[
        list[Path],
        typer.Option("--recordings", help="Recordings to sample frames from (repeatable)."),
    ],
    vlm: Annotated[
        str,
        typer.Option(
            "--vlm",
            help="Chat VLM: a hub id (e.g. Qwen/Qwen3-VL-8B-Instruct, from the local "
            "cache) or a local folder.",
        ),
    ],
    description: Annotated[
        str | None,
        typer.Option(
            "--description", help="The robot in words (default: the profile's description)."
        ),
    ] = None,
    profiles_file: ProfilesFileOpt = DEFAULT_PROFILES_PATH,
    out: Annotated[
        Path,
        typer.Option(
            "--out",
            help="Profiles file to write (the input with this profile's vector "
            "replaced), plus `<out>.<profile>.vlm.json` provenance.",
        ),
    ] = Path("profiles-derived.toml"),
    frames: Annotated[
        int, typer.Option("--frames", min=1, max=64, help="Frames sampled uniformly.")
    ] = 8,
    samples: Annotated[
        int, typer.Option("--samples", min=1, max=32, help="Answers per query (median).")
    ] = 3,
    seed: Annotated[int, typer.Option("--seed")] = 0,
    revision: Annotated[
        str | None, typer.Option("--revision", help="Hub revision of --vlm.")
    ] = None,
) -> None:
    """A profile's traversability vector from a vision-language model (the paper's way):
    uniformly sampled frames + the robot's description, several answers, the median."""
    from catviz.core.paths import check_output_file
    from catviz.vlm.derive import DeriveConfig, derive_profile, provenance_path

    check_output_file(out, "--out", [*recordings, profiles_file])
    result = derive_profile(
        profile,
        recordings,
        vlm,
        profiles_file,
        out,
        DeriveConfig(frames=frames, samples=samples, seed=seed),
        description=description,
        revision=revision,
    )
    for cls, s in result.items():
        flag = "  (samples disagree)" if s.flagged else ""
        print(f"{cls:8s} {bar(s.median)}  spread {s.spread:.2f}{flag}")
    print(f"wrote {out} and {provenance_path(out, profile)}; use it with --profiles-file {out}")
