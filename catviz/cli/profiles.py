"""``catviz profiles show`` and ``catviz profiles derive``: the options, handed over as a
:class:`~catviz.vlm.show.ShowRequest` / :class:`~catviz.vlm.derive.DeriveRequest`; the work
is :func:`catviz.vlm.show.show_profiles` and :func:`catviz.vlm.derive.run_derive`."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from catviz.cli import options as opts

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
    from catviz.vlm.show import ShowRequest, show_profiles

    show_profiles(ShowRequest(profiles_file=profiles_file, diff=diff))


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
    from catviz.vlm.derive import DeriveRequest, run_derive

    run_derive(
        DeriveRequest(
            profile=profile,
            recordings=tuple(recordings),
            vlm=vlm,
            description=description,
            profiles_file=profiles_file,
            out=out,
            frames=frames,
            samples=samples,
            seed=seed,
            revision=revision,
        )
    )


app.command("show")(show)
app.command("derive")(derive)
