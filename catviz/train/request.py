"""``catviz train`` as a library call: a :class:`TrainRequest` (the command's flags) and
:func:`train_checkpoint`, which checks them, builds the :class:`~catviz.train.commands.RunConfig`
and runs :func:`~catviz.train.commands.run_training`."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path

from catviz.config import ReplayConfig
from catviz.core.assets import CATWORLD_CHECKPOINT
from catviz.core.errors import CatvizError
from catviz.io.holdout import DEFAULT_GAP_M, DEFAULT_HOLDOUT_FRACTION
from catviz.profiles import DEFAULT_PROFILES_PATH
from catviz.train.settings import (
    DENSE_FALLBACK,
    EVERY,
    GEOMETRIC_DEMOTION,
    NEGATIVE_SOURCES,
    REAL_CATWORLD_LABELS,
    REAL_NEGATIVES,
    REAL_SHARED_LABELS,
    VAL_FRACTION,
    TrainConfig,
)

_T = TrainConfig()  # every default is read from the dataclasses, never retyped


def flag_problems(
    *,
    epochs: int,
    batch_size: int,
    lr: float,
    weight_decay: float,
    every: int,
    val_fraction: float,
    threads: int | None,
) -> list[str]:
    """Every out-of-range training flag, as "--flag value: what it must be" lines."""
    problems = [
        f"--{name.replace('_', '-')} {v}: must be 1 or more"
        for name, v in (
            ("epochs", epochs),
            ("batch_size", batch_size),
            ("every", every),
            ("threads", threads),
        )
        if v is not None and v < 1
    ]
    if not (math.isfinite(lr) and 0 < lr <= 1):  # AdamW diverges long before lr = 1
        problems.append(f"--lr {lr}: must be a finite number in (0, 1]")
    if not (math.isfinite(weight_decay) and 0 <= weight_decay <= 1):
        problems.append(f"--weight-decay {weight_decay}: must be a finite number in [0, 1]")
    if not 0 <= val_fraction < 1:
        problems.append(f"--val-fraction {val_fraction}: must be in [0, 1)")
    return problems


@dataclass(frozen=True, kw_only=True)
class TrainRequest:
    """``catviz train``'s flags (see its help): ``recordings`` and/or ``real`` to train on,
    ``out`` the checkpoint folder; ``lr`` / ``weight_decay`` AdamW's, ``hold_out_gap``
    metres; ``config``: how the recordings are read (``--config`` and its flags)."""

    out: Path
    recordings: Path | None = None
    real: list[Path] | None = None
    real_robot: str = "car"
    real_every: int = 1
    hold_out_route: float = DEFAULT_HOLDOUT_FRACTION
    hold_out_gap: float = DEFAULT_GAP_M
    real_negatives: str = REAL_NEGATIVES
    real_shared_labels: bool = REAL_SHARED_LABELS
    real_catworld_labels: bool = REAL_CATWORLD_LABELS
    geometric_demotion: bool = GEOMETRIC_DEMOTION
    labels: Path | None = None
    dense_fallback: str = DENSE_FALLBACK
    init: Path = CATWORLD_CHECKPOINT
    pretrain_lite: bool = False
    epochs: int = _T.epochs
    batch_size: int = _T.batch_size
    lr: float = _T.lr
    weight_decay: float = _T.weight_decay
    pretrain_epochs: int | None = None
    no_paired_labels: bool = False
    perturb_vectors: float = _T.perturb_vectors
    demoted_negatives: float = _T.loss.demoted_negatives
    bf16: bool = _T.bf16
    lr_schedule: str = _T.lr_schedule
    val_every: int = _T.val_every
    seed: int = _T.seed
    every: int = EVERY
    val_fraction: float = VAL_FRACTION
    val_recordings: Path | None = None
    profiles_file: Path | None = None
    cache_dir: Path | None = None
    run_dir: Path | None = None
    resume: bool = False
    device: str = "auto"
    threads: int | None = None
    progress: bool = True
    config: ReplayConfig = field(default_factory=ReplayConfig)

    def __post_init__(self) -> None:
        problems = flag_problems(
            epochs=self.epochs,
            batch_size=self.batch_size,
            lr=self.lr,
            weight_decay=self.weight_decay,
            every=self.every,
            val_fraction=self.val_fraction,
            threads=self.threads,
        )
        if problems:
            raise CatvizError(f"{len(problems)} invalid flag(s): {'; '.join(problems)}")
        if self.recordings is None and not self.real:
            raise CatvizError("nothing to train on: give --recordings FOLDER and/or --real BAG")
        if self.real_negatives not in NEGATIVE_SOURCES:
            raise CatvizError(
                f"--real-negatives {self.real_negatives!r}: choose one of "
                f"{', '.join(NEGATIVE_SOURCES)}"
            )


def train_checkpoint(req: TrainRequest) -> None:
    """Check the flags (every out-of-range one in one line), the inputs and outputs, then
    train a CAT checkpoint into ``req.out``: InfoNCE against per-robot prototypes
    (paper III-C)."""
    from catviz.core.paths import check_output_dir
    from catviz.train.commands import RealRuns, RunConfig, default_cache_dir, run_training
    from catviz.train.loop import TrainConfig
    from catviz.train.losses import LossConfig
    from catviz.train.pretrain import HeadFitConfig, PretrainConfig

    inputs = [*([req.recordings] if req.recordings else []), *(req.real or [])]
    check_output_dir(
        req.out, "--out", [*inputs, *([req.val_recordings] if req.val_recordings else [])]
    )
    if req.cache_dir is not None:  # a file there was a traceback when the first entry was written
        check_output_dir(req.cache_dir, "--cache-dir", inputs)
    train_cfg = TrainConfig(
        epochs=req.epochs,
        batch_size=req.batch_size,
        lr=req.lr,
        weight_decay=req.weight_decay,
        seed=req.seed,
        loss=LossConfig(demoted_negatives=req.demoted_negatives),
        paired_labels=not req.no_paired_labels,
        perturb_vectors=req.perturb_vectors,
        bf16=req.bf16,
        val_every=req.val_every,
        lr_schedule=req.lr_schedule,
        catworld_labels_real_robots=req.real_catworld_labels,
        geometric_demotion=req.geometric_demotion,
    )
    pretrain_cfg = replace(PretrainConfig(), seed=req.seed)
    head_cfg = replace(HeadFitConfig(), seed=req.seed)
    if req.pretrain_epochs is not None:
        pretrain_cfg = replace(pretrain_cfg, epochs=req.pretrain_epochs)
        head_cfg = replace(head_cfg, epochs=req.pretrain_epochs)
    cfg = RunConfig(
        recordings=req.recordings,
        real=RealRuns(
            list(req.real),
            robot=req.real_robot,
            every=req.real_every,
            holdout=req.hold_out_route or None,
            gap_m=req.hold_out_gap,
            negatives=req.real_negatives,
            shared_labels=req.real_shared_labels,
        )
        if req.real
        else None,
        out=req.out,
        labels=req.labels,
        dense_fallback=req.dense_fallback,
        init=req.init,
        profiles_file=req.profiles_file or DEFAULT_PROFILES_PATH,
        run_dir=req.run_dir,
        cache_dir=req.cache_dir or default_cache_dir(),
        every=req.every,
        val_fraction=req.val_fraction,
        val_recordings=req.val_recordings,
        pretrain=req.pretrain_lite,
        pretrain_config=pretrain_cfg,
        head_config=head_cfg,
        train_config=train_cfg,
        resume=req.resume,
        progress=req.progress,
        threads=req.threads,
        device=req.device,
        recording=req.config,
    )
    run_training(cfg)
