"""``catviz ablate``: the options; the work
is :func:`catviz.eval.ablation.run_ablation`."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from catviz.cli import options as opts
from catviz.core.assets import SHIPPED_CHECKPOINT
from catviz.core.errors import CatvizError
from catviz.core.paths import check_output_dir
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
    init: Annotated[
        Path, typer.Option("--init", help="Checkpoint giving the frozen encoder + segmenter.")
    ] = SHIPPED_CHECKPOINT,
    labels: Annotated[
        Path | None,
        typer.Option(
            "--labels",
            help="Labels root (`labels/<recording>/`); default: each route grown "
            "over the segmenter's terrain segments as the dense mask.",
        ),
    ] = None,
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
    from catviz.catalog import TEST_SPLIT
    from catviz.eval.ablation import AblationBudget, run_ablation, variants_named

    chosen = variants_named(variants)
    check_output_dir(out, "--out", [recordings])
    test_runs = [recordings / name for name in TEST_SPLIT if (recordings / name).exists()]
    if not test_runs:
        raise CatvizError(
            f"{recordings}: none of the held-out runs "
            f"({', '.join(TEST_SPLIT)}) inside; run `catviz synth --all`"
        )
    budget = AblationBudget(max_steps=steps, every=every, eval_every=every, seed=seed)
    table = run_ablation(
        recordings,
        out,
        init=init,
        labels=labels,
        budget=budget,
        variants=chosen,
        test_runs=test_runs,
        progress=progress,
        threads=threads,
    )
    print(table.markdown())
    print(f"wrote {out}/table4.md (.csv, .json) and ablation.json")
