"""``catviz synth``: catworld recordings and the contact sheet (the work:
:func:`catviz.synth.batch.render_batch`).

Examples::

    catviz synth --scene stairs-plaza --robot legged --out recordings/
    catviz synth --all --out recordings/          # every bundled recording
    catviz synth --preview docs/catworld.png      # only the contact sheet
    catviz synth --split train --seeds 3    # into ~/.cache/catviz/catworld/train
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from catviz.catalog import DEFAULT_SPLIT_SEEDS, HELD_OUT_SCENE, SCENE_NAMES, SPLIT_NAMES
from catviz.profiles import PROFILE_NAMES
from catviz.synth import DEFAULT_DURATION_S, DEFAULT_RATE_HZ, DEFAULT_SEED


def synth(
    scene: Annotated[
        str | None, typer.Option("--scene", help=f"Scene to render: {', '.join(SCENE_NAMES)}.")
    ] = None,
    robot: Annotated[
        str | None,
        typer.Option(
            "--robot",
            help=f"Robot profile whose route and camera to use: {', '.join(PROFILE_NAMES)}.",
        ),
    ] = None,
    all_: Annotated[
        bool,
        typer.Option(
            "--all", help="Regenerate every bundled recording (see recordings/README.md)."
        ),
    ] = False,
    out: Annotated[
        Path | None,
        typer.Option(
            "--out",
            help="Folder the bag folders are written to (default: recordings/, or "
            "`~/.cache/catviz/catworld/<split>` with --split).",
        ),
    ] = None,
    seed: Annotated[
        int, typer.Option("--seed", help="Random seed: the same seed gives byte-identical bags.")
    ] = DEFAULT_SEED,
    preview: Annotated[
        Path | None,
        typer.Option(
            "--preview",
            help="Also write a contact sheet PNG: one row per scene with RGB, "
            "depth, semantic GT and the wheeled and legged GT masks.",
        ),
    ] = None,
    duration: Annotated[
        float, typer.Option("--duration", help="Length of each recording in seconds.")
    ] = DEFAULT_DURATION_S,
    rate: Annotated[
        float,
        typer.Option("--rate", help="Camera frame rate in Hz (odometry and TF run at 50 Hz)."),
    ] = (DEFAULT_RATE_HZ),
    frames: Annotated[
        int | None,
        typer.Option("--frames", help="Stop after this many camera frames (quick tests)."),
    ] = None,
    jobs: Annotated[
        int, typer.Option("--jobs", help="Recordings rendered in parallel (one process each).")
    ] = 2,
    split: Annotated[
        str | None,
        typer.Option(
            "--split",
            help=f"Render a seed split ({', '.join(SPLIT_NAMES)}): --seeds seeds of "
            f"every scene type, wheeled and legged, as `<scene>-s<seed>_<robot>`; "
            f"test adds the held-out type {HELD_OUT_SCENE}. --out defaults to "
            f"`~/.cache/catviz/catworld/<split>`.",
        ),
    ] = None,
    seeds: Annotated[
        int, typer.Option("--seeds", help="Seeds per scene type in a --split.")
    ] = DEFAULT_SPLIT_SEEDS,
) -> None:
    """Render catworld recordings (ROS 2 mcap bags with ground truth) and/or a contact sheet."""
    from catviz.synth.batch import SynthRequest, render_batch

    render_batch(
        SynthRequest(
            scene=scene,
            robot=robot,
            all_=all_,
            out=out,
            seed=seed,
            preview=preview,
            duration=duration,
            rate=rate,
            frames=frames,
            jobs=jobs,
            split=split,
            seeds=seeds,
        )
    )
