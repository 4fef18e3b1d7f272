"""``catviz ablate``: the options, handed over as an
:class:`~catviz.eval.ablation.AblationRequest`; the work is
:func:`catviz.eval.ablation.run_ablation`."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from catviz.cli import options as opts
from catviz.core.assets import CATWORLD_CHECKPOINT
from catviz.eval.defaults import ABLATION_EVERY, ABLATION_STEPS


def ablate(
    recordings: Annotated[
        Path,
        typer.Option(
            "--recordings",
            help="Folder of catworld recordings (training runs are trained on, "
            "the held-out split is evaluated).",
        ),
    ] = Path("recordings"),
    out: Annotated[
        Path,
        typer.Option(
            "--out", help="One checkpoint folder per variant, table4.md/.csv/.json, ablation.json."
        ),
    ] = Path("results/ablation"),
    init: opts.InitOpt = CATWORLD_CHECKPOINT,
    labels: opts.LabelsRootOpt = None,
    variants: Annotated[
        str | None,
        typer.Option(
            "--variants",
            help="Comma-separated subset: uniform, concat, global, shared, "
            "multiple, full (default all).",
        ),
    ] = None,
    steps: Annotated[
        int, typer.Option("--steps", min=1, help="Training steps per variant.")
    ] = ABLATION_STEPS,
    every: Annotated[
        int, typer.Option("--every", min=1, help="Keep every N-th frame.")
    ] = ABLATION_EVERY,
    seed: Annotated[int, typer.Option("--seed")] = 0,
    threads: opts.ThreadsOpt = None,
    progress: opts.ProgressOpt = True,
) -> None:
    """Table IV: train every ablation variant with one small budget, evaluate each."""
    from catviz.eval.ablation import AblationRequest, run_ablation

    run_ablation(
        AblationRequest(
            recordings=recordings,
            out=out,
            init=init,
            labels=labels,
            variants=variants,
            steps=steps,
            every=every,
            seed=seed,
            threads=threads,
            progress=progress,
        )
    )
