"""``catviz profiles show`` and ``catviz profiles derive``: the options; the work is
:func:`catviz.vlm.show.vector_table` and :func:`catviz.vlm.derive.derive_profile`."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from catviz.cli import options as opts
from catviz.profiles import DEFAULT_PROFILES_PATH

app = typer.Typer(
    help="Robot profiles: show their vectors; derive one with a VLM.", no_args_is_help=True
)


def show(
    profiles_file: opts.ProfilesFileOpt = None,
    diff: Annotated[
        tuple[str, str] | None,
        typer.Option("--diff", help="Two profiles side by side with their difference."),
    ] = None,
) -> None:
    """Every profile's traversability vector side by side, a bar per class."""
    from rich.console import Console

    from catviz.vlm.show import vector_table

    Console().print(vector_table(profiles_file or DEFAULT_PROFILES_PATH, diff))


def derive(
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
    profiles_file: opts.ProfilesFileOpt = None,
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
    from catviz.vlm.show import bar

    profiles_file = profiles_file or DEFAULT_PROFILES_PATH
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


app.command("show")(show)
app.command("derive")(derive)
