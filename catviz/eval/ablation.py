"""``catviz ablate``: Table IV on catworld — train each ablation variant, evaluate it.

Every variant (:data:`VARIANTS`, the model issue's conditioning and prototype options)
is trained by :func:`catviz.train.commands.run_training` with ONE shared budget
(:class:`AblationBudget`): the frozen lite encoder and segmenter of ``--init`` (default
the shipped ``model/cat-lite``), a decoder from the same seeded random init, the same
training frames, steps and seed. Then each checkpoint is evaluated on the held-out split
(``catviz.catalog.TEST_SPLIT``) by :func:`catviz.eval.evaluate.evaluate_recordings`:
Path-vs-Rest AUROC against each run's own buffered trajectory, and Embodiment AUROC
(Emb-W / Emb-L) between the wheeled and the legged run's routes.

The budget is small (minutes per variant on a laptop CPU), so the absolute numbers are
those of short training; the comparison is what the table is for. A variant whose
checkpoint already exists in ``out/<variant>/`` is not retrained (delete it to redo).

The command hands its flags over as an :class:`AblationRequest`; :func:`run_ablation`
finds the held-out runs, checks the output folder, builds the budget and calls
:func:`score_variants`, which trains and evaluates.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from catviz.catalog import TEST_SPLIT
from catviz.core.assets import CATWORLD_CHECKPOINT
from catviz.core.errors import CatvizError
from catviz.core.paths import check_output_dir
from catviz.eval.defaults import ABLATION_EVERY, ABLATION_STEPS
from catviz.eval.evaluate import DatasetResult, evaluate_recordings
from catviz.eval.tables import Table, table4, write_json, write_table


@dataclass(frozen=True)
class Variant:
    """One row of Table IV: a name (folder), the paper's label, the CATConfig changes."""

    name: str
    label: str
    overrides: dict[str, Any]
    group: str  # "Conditioning", "Prototype" or "" (the full model)


VARIANTS: tuple[Variant, ...] = (
    Variant("uniform", "Uniform capability", {"conditioning": "uniform"}, "Conditioning"),
    Variant("concat", "Concatenation", {"conditioning": "concat"}, "Conditioning"),
    Variant("global", "Global modulation", {"conditioning": "global"}, "Conditioning"),
    Variant("shared", "Shared prototype", {"prototype": "shared"}, "Prototype"),
    Variant(
        "multiple",
        "Multiple prototypes (k = 3)",
        {"prototype": "multiple", "num_prototypes": 3},
        "Prototype",
    ),
    Variant("full", "CAT (full)", {}, ""),
)


@dataclass(frozen=True)
class AblationBudget:
    """What every variant gets. max_steps: optimiser steps of ``batch_size`` frames (each
    decoded for every profile); every: keep every N-th frame of each recording, for
    training and for the held-out evaluation."""

    max_steps: int = ABLATION_STEPS
    batch_size: int = 4
    every: int = ABLATION_EVERY
    eval_every: int = ABLATION_EVERY
    seed: int = 0
    lr: float = 3e-4


def variants_named(names: str | None) -> list[Variant]:
    """Variants by comma-separated names (None = all), in table order."""
    if not names:
        return list(VARIANTS)
    wanted = [n.strip() for n in names.split(",") if n.strip()]
    known = {v.name: v for v in VARIANTS}
    bad = [n for n in wanted if n not in known]
    if bad:
        raise CatvizError(f"unknown variant(s) {', '.join(bad)}; choose from {', '.join(known)}")
    return [v for v in VARIANTS if v.name in wanted]


@dataclass(frozen=True, kw_only=True)
class AblationRequest:
    """``catviz ablate``'s flags: ``variants`` comma-separated names as given (None: all),
    ``steps`` optimiser steps per variant, ``every`` the N of every N-th frame for training
    and the held-out evaluation. The names, steps and N are checked when it is made; the
    folders, by :func:`run_ablation` before anything trains."""

    recordings: Path = Path("recordings")
    out: Path = Path("results/ablation")
    init: Path = CATWORLD_CHECKPOINT
    labels: Path | None = None
    variants: str | None = None
    steps: int = ABLATION_STEPS
    every: int = ABLATION_EVERY
    seed: int = 0
    threads: int | None = None
    progress: bool = True

    def __post_init__(self) -> None:
        variants_named(self.variants)  # unknown names: one line, before any work
        for flag, value in (("--steps", self.steps), ("--every", self.every)):
            if value < 1:
                raise CatvizError(f"{flag} {value}: must be at least 1")

    def chosen(self) -> list[Variant]:
        """The variants to train, in table order."""
        return variants_named(self.variants)

    def budget(self) -> AblationBudget:
        """The one budget every variant gets; training and evaluation keep the same frames."""
        return AblationBudget(
            max_steps=self.steps, every=self.every, eval_every=self.every, seed=self.seed
        )


def held_out_runs(recordings: Path) -> list[Path]:
    """The runs of the held-out split (``catviz.catalog.TEST_SPLIT``) inside
    ``recordings``; none there is a user error naming the fix."""
    runs = [recordings / name for name in TEST_SPLIT if (recordings / name).exists()]
    if not runs:
        raise CatvizError(
            f"{recordings}: none of the held-out runs "
            f"({', '.join(TEST_SPLIT)}) inside; run `catviz synth --all`"
        )
    return runs


def run_ablation(req: AblationRequest, log: Callable[[str], None] = print) -> Table:
    """``catviz ablate``: check ``req.out`` (it may not hold ``req.recordings``) and the
    held-out runs, train and score every chosen variant (:func:`score_variants`), print
    Table IV and where it was written; returns the table."""
    check_output_dir(req.out, "--out", [req.recordings])
    test_runs = held_out_runs(req.recordings)
    table = score_variants(
        req.recordings,
        req.out,
        init=req.init,
        labels=req.labels,
        budget=req.budget(),
        variants=req.chosen(),
        test_runs=test_runs,
        progress=req.progress,
        threads=req.threads,
        log=log,
    )
    log(table.markdown())
    log(f"wrote {req.out}/table4.md (.csv, .json) and ablation.json")
    return table


def score_variants(
    recordings: Path,
    out: Path,
    *,
    init: Path,
    labels: Path | None,
    budget: AblationBudget,
    variants: list[Variant],
    test_runs: list[Path],
    progress: bool = True,
    threads: int | None = None,
    log: Callable[[str], None] = print,
) -> Table:
    """Train (or reuse) each variant's checkpoint under ``out/``, evaluate it on
    ``test_runs`` and write Table IV (``out/table4.md|csv|json``, ``out/ablation.json``)."""
    import math

    import torch

    from catviz.cat.inference import CATRunner
    from catviz.core.provenance import command_line, git_commit, portable_path
    from catviz.profiles import load_profiles
    from catviz.train.commands import RunConfig, run_training
    from catviz.train.loop import TrainConfig

    if threads:
        torch.set_num_threads(threads)
    profiles = load_profiles()
    epochs = max(1, math.ceil(budget.max_steps / 10))  # an upper bound; max_steps stops it
    results: list[tuple[str, DatasetResult]] = []
    record: dict[str, Any] = {
        "command": command_line(),
        "commit": git_commit(),
        "budget": asdict(budget),
        "init": portable_path(init),
        "labels": str(labels) if labels else None,
        "test_runs": [p.name for p in test_runs],
        "variants": {},
    }
    for v in variants:
        ckpt = out / v.name
        t0 = time.perf_counter()
        if (ckpt / "model.safetensors").is_file() and (ckpt / "config.json").is_file():
            log(f"{v.name}: checkpoint exists in {ckpt}; not retrained")
            trained_s = None
        else:
            log(f"{v.name}: training ({v.label}, {budget.max_steps} steps)")
            run_training(
                RunConfig(
                    recordings=recordings,
                    out=ckpt,
                    labels=labels,
                    init=init,
                    run_dir=out / "runs" / v.name,
                    cache_dir=out / "cache",
                    every=budget.every,
                    train_config=TrainConfig(
                        epochs=epochs,
                        batch_size=budget.batch_size,
                        lr=budget.lr,
                        seed=budget.seed,
                        max_steps=budget.max_steps,
                    ),
                    cat_overrides=v.overrides,
                    progress=progress,
                    threads=threads,
                ),
                log=log,
            )
            trained_s = round(time.perf_counter() - t0, 1)
        runner = CATRunner.from_checkpoint(ckpt)
        res = evaluate_recordings(
            runner, test_runs, profiles, every=budget.eval_every, baselines=False, name="held-out"
        )
        results.append((f"{v.group}: {v.label}" if v.group else v.label, res))
        m = res.averages.means()
        record["variants"][v.name] = {
            "label": v.label,
            "overrides": v.overrides,
            "train_seconds": trained_s,
            "result": res.to_dict(),
        }
        log(
            f"{v.name}: AUROC {m.get('t2/cat/auroc', math.nan):.3f}  Emb-W "
            f"{m.get('emb/cat/emb_w', math.nan):.3f}  Emb-L "
            f"{m.get('emb/cat/emb_l', math.nan):.3f}"
        )
    counts = results[0][1].averages.counts() if results else {}
    notes = [
        f"every variant: {budget.max_steps} steps of {budget.batch_size} frames, seed "
        f"{budget.seed}, lr {budget.lr:g}, every N-th training frame (N = "
        f"{budget.every}); "
        f"frozen encoder + segmenter of {init.name}; "
        "dense masks: "
        + (
            f"labels in {labels.name}"
            if labels
            else "routes grown over the segmenter's terrain segments"
        ),
        f"held-out: {', '.join(p.name for p in test_runs)}, every N-th frame (N = "
        f"{budget.eval_every}); AUROC over {counts.get('t2/cat/auroc', 0)} frames (own "
        "trajectory), "
        f"Emb-W/L over {counts.get('emb/cat/emb_l', 0)} frames (both routes visible)",
    ]
    table = table4(results, notes)
    write_table(table, out)
    write_json(record, out / "ablation.json")
    return table
