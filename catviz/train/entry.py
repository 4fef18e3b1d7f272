"""The ``catviz train`` command line: only the options, so the CLI starts fast.

The training code (torch, the model, the data pipeline) is imported when the command
runs, not when ``catviz --help`` or another command starts. The work is done by
:func:`catviz.train.commands.run_training`.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path
from typing import Annotated

import typer

from catviz import options as opts
from catviz.core.assets import SHIPPED_CHECKPOINT
from catviz.core.errors import CatvizError
from catviz.io.holdout import DEFAULT_GAP_M, DEFAULT_HOLDOUT_FRACTION
from catviz.profiles import DEFAULT_PROFILES_PATH
from catviz.train.settings import (
    DENSE_FALLBACK,
    EVERY,
    NEGATIVE_SOURCES,
    REAL_NEGATIVES,
    REAL_SHARED_LABELS,
    VAL_FRACTION,
    TrainConfig,
)

DEFAULT_INIT = SHIPPED_CHECKPOINT
_T = TrainConfig()  # every option's default is read from the dataclasses, never retyped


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


def train_command(
    out: Annotated[
        Path,
        typer.Option("--out", help="Checkpoint folder to write (config.json + model.safetensors)."),
    ],
    recordings: Annotated[
        Path | None,
        typer.Option(
            "--recordings",
            help="A recording or a folder of recordings with catworld ground truth (ROS 2 "
            "bag folders, .bag files). Held-out test runs inside are skipped.",
        ),
    ] = None,
    real: Annotated[
        list[Path] | None,
        typer.Option(
            "--real",
            help="A real robot's recording (repeatable): its route labels the decoder, its "
            "depth geometry the segmenter head; the end of its route is held out "
            "(--hold-out-route).",
        ),
    ] = None,
    real_robot: Annotated[
        str,
        typer.Option("--real-robot", help="The profile that drove the --real recordings."),
    ] = "car",
    real_every: Annotated[
        int, typer.Option("--real-every", min=1, help="Keep every N-th frame of --real.")
    ] = 1,
    hold_out_route: Annotated[
        float,
        typer.Option(
            "--hold-out-route",
            help="Share of each --real route, at its end, never trained on (for `catviz "
            "eval --real`); 0 trains on all of it.",
        ),
    ] = DEFAULT_HOLDOUT_FRACTION,
    hold_out_gap: Annotated[
        float,
        typer.Option(
            "--hold-out-gap",
            help="Metres of route before the held-out part also left out (what the camera "
            "saw of it ahead).",
        ),
    ] = DEFAULT_GAP_M,
    real_negatives: Annotated[
        str,
        typer.Option(
            "--real-negatives",
            help="Where a --real frame's negative pixels come from: 'sure-background' (the "
            "labeler's: above the horizon or well above the path) or 'outside' (every pixel "
            "off the route, the paper's; it teaches undriven pavement as untraversable).",
        ),
    ] = REAL_NEGATIVES,
    real_shared_labels: Annotated[
        bool,
        typer.Option(
            "--real-shared-labels/--real-own-labels",
            help="Whether a --real route labels every profile or only --real-robot's (and "
            "the profiles without recordings).",
        ),
    ] = REAL_SHARED_LABELS,
    labels: Annotated[
        Path | None,
        typer.Option(
            "--labels",
            help="Labels root with one `catviz label` folder per recording "
            "(`labels/<recording>/`). Frames without a label use "
            "--dense-fallback.",
        ),
    ] = None,
    dense_fallback: Annotated[
        str,
        typer.Option(
            "--dense-fallback",
            help="Dense mask of a frame without a label: 'segments' (the "
            "route grown over the segmenter's terrain segments) or "
            "'buffered-trajectory'.",
        ),
    ] = DENSE_FALLBACK,
    init: Annotated[
        Path,
        typer.Option(
            "--init",
            help="Checkpoint giving the frozen encoder + segmenter and the decoder "
            "dims (the decoder itself starts from a seeded random init).",
        ),
    ] = DEFAULT_INIT,
    pretrain_lite: Annotated[
        bool,
        typer.Option(
            "--pretrain-lite",
            help="First train the segmenter on the recordings' /gt/semantic "
            "(catworld): the terrain head on the frozen EfficientNet "
            "maps, or a fresh lite encoder + lite segmenter, after the "
            "--init checkpoint's kind.",
        ),
    ] = False,
    epochs: Annotated[int, typer.Option("--epochs", help="Decoder epochs.")] = _T.epochs,
    batch_size: Annotated[
        int,
        typer.Option(
            "--batch-size", help="Frames per global batch (each decoded for every profile)."
        ),
    ] = _T.batch_size,
    lr: Annotated[float, typer.Option("--lr", help="AdamW learning rate.")] = _T.lr,
    weight_decay: Annotated[
        float, typer.Option("--weight-decay", help="AdamW weight decay.")
    ] = _T.weight_decay,
    pretrain_epochs: Annotated[
        int | None,
        typer.Option(
            "--pretrain-epochs",
            help="Epochs of --pretrain-lite (default: the pretraining config's).",
        ),
    ] = None,
    no_paired_labels: Annotated[
        bool,
        typer.Option(
            "--no-paired-labels",
            help="Label each frame for its own robot only (the paper's "
            "setting), not also with the paired run's route.",
        ),
    ] = False,
    perturb_vectors: Annotated[
        float,
        typer.Option(
            "--perturb-vectors",
            min=0.0,
            max=1.0,
            help="Per step and profile, the probability of decoding with a random "
            "traversability vector, labelled by every route in the frame that this "
            "vector does not demote (0: the profiles' own vectors only).",
        ),
    ] = _T.perturb_vectors,
    demoted_negatives: Annotated[
        float,
        typer.Option(
            "--demoted-negatives",
            min=0.0,
            max=1.0,
            help="Share of each frame's negative samples drawn from its demoted pixels (route "
            "ground the profile's vector forbids), when it has any; 0: the paper's "
            "uniform draw over all negatives.",
        ),
    ] = _T.loss.demoted_negatives,
    bf16: Annotated[
        bool,
        typer.Option(
            "--bf16",
            help="Decoder forward under bfloat16 autocast (loss and optimizer in "
            "float32): ~1.9x faster on CPUs with AMX and on GPUs, slower on "
            "CPUs without bf16 units.",
        ),
    ] = _T.bf16,
    lr_schedule: Annotated[
        str, typer.Option("--lr-schedule", help="'cosine' (decay to 0 over the run) or 'constant'.")
    ] = _T.lr_schedule,
    val_every: Annotated[
        int,
        typer.Option("--val-every", min=1, help="Validate after every N-th epoch (and the last)."),
    ] = _T.val_every,
    seed: Annotated[
        int, typer.Option("--seed", help="Seed: the same seed, data and machine reproduce a run.")
    ] = _T.seed,
    every: Annotated[
        int, typer.Option("--every", help="Keep every N-th frame of each recording.")
    ] = EVERY,
    val_fraction: Annotated[
        float,
        typer.Option("--val-fraction", help="First share of each recording used for validation."),
    ] = VAL_FRACTION,
    val_recordings: Annotated[
        Path | None,
        typer.Option(
            "--val-recordings",
            help="Separate validation recordings (e.g. `catviz synth "
            "--split val`); then every frame of --recordings trains "
            "and --val-fraction is not used.",
        ),
    ] = None,
    profiles_file: Annotated[
        Path, typer.Option("--profiles-file", help="Robot profiles (traversability vectors).")
    ] = DEFAULT_PROFILES_PATH,
    cache_dir: Annotated[
        Path | None,
        typer.Option("--cache-dir", help="Feature cache (default ~/.cache/catviz/features)."),
    ] = None,
    run_dir: Annotated[
        Path | None,
        typer.Option(
            "--run-dir", help="Curves (curves.csv, steps.csv) and resumable state; default --out."
        ),
    ] = None,
    resume: Annotated[
        bool,
        typer.Option(
            "--resume", help="Continue from the state saved after the last finished epoch."
        ),
    ] = False,
    device: Annotated[
        str,
        typer.Option(
            "--device",
            help="auto (a GPU when torch sees one, else the CPU), cuda or cpu. Under "
            "torchrun each process takes the GPU of its LOCAL_RANK and the "
            "processes talk over NCCL (gloo on the CPU).",
        ),
    ] = "auto",
    threads: Annotated[
        int | None, typer.Option("--threads", help="torch CPU threads (default: torch's choice).")
    ] = None,
    progress: Annotated[
        bool, typer.Option("--progress/--no-progress", help="Show a progress bar.")
    ] = True,
    config_file: opts.ConfigOpt = None,
    rgb_topic: opts.RgbOpt = None,
    depth_topic: opts.DepthOpt = None,
    camera_info_topic: opts.InfoOpt = None,
    pose_topic: opts.PoseOpt = None,
    intrinsics: opts.IntrinsicsOpt = None,
) -> None:
    """Train a CAT checkpoint: InfoNCE against per-robot prototypes (paper III-C)."""
    from catviz.core.paths import check_output_dir
    from catviz.train.commands import RealRuns, RunConfig, default_cache_dir, run_training
    from catviz.train.loop import TrainConfig
    from catviz.train.losses import LossConfig
    from catviz.train.pretrain import HeadFitConfig, PretrainConfig

    problems = flag_problems(
        epochs=epochs,
        batch_size=batch_size,
        lr=lr,
        weight_decay=weight_decay,
        every=every,
        val_fraction=val_fraction,
        threads=threads,
    )
    if problems:
        raise CatvizError(f"{len(problems)} invalid flag(s): {'; '.join(problems)}")
    if recordings is None and not real:
        raise CatvizError("nothing to train on: give --recordings FOLDER and/or --real BAG")
    if real_negatives not in NEGATIVE_SOURCES:
        raise CatvizError(
            f"--real-negatives {real_negatives!r}: choose one of {', '.join(NEGATIVE_SOURCES)}"
        )
    inputs = [*([recordings] if recordings else []), *(real or [])]
    check_output_dir(out, "--out", [*inputs, *([val_recordings] if val_recordings else [])])
    if cache_dir is not None:  # a file there was a traceback when the first entry was written
        check_output_dir(cache_dir, "--cache-dir", inputs)
    train_cfg = TrainConfig(
        epochs=epochs,
        batch_size=batch_size,
        lr=lr,
        weight_decay=weight_decay,
        seed=seed,
        loss=LossConfig(demoted_negatives=demoted_negatives),
        paired_labels=not no_paired_labels,
        perturb_vectors=perturb_vectors,
        bf16=bf16,
        val_every=val_every,
        lr_schedule=lr_schedule,
    )
    pretrain_cfg = replace(PretrainConfig(), seed=seed)
    head_cfg = replace(HeadFitConfig(), seed=seed)
    if pretrain_epochs is not None:
        pretrain_cfg = replace(pretrain_cfg, epochs=pretrain_epochs)
        head_cfg = replace(head_cfg, epochs=pretrain_epochs)
    cfg = RunConfig(
        recordings=recordings,
        real=RealRuns(
            list(real),
            robot=real_robot,
            every=real_every,
            holdout=hold_out_route or None,
            gap_m=hold_out_gap,
            negatives=real_negatives,
            shared_labels=real_shared_labels,
        )
        if real
        else None,
        out=out,
        labels=labels,
        dense_fallback=dense_fallback,
        init=init,
        profiles_file=profiles_file,
        run_dir=run_dir,
        cache_dir=cache_dir or default_cache_dir(),
        every=every,
        val_fraction=val_fraction,
        val_recordings=val_recordings,
        pretrain=pretrain_lite,
        pretrain_config=pretrain_cfg,
        head_config=head_cfg,
        train_config=train_cfg,
        resume=resume,
        progress=progress,
        threads=threads,
        device=device,
        recording=opts.recording_config(
            config_file, rgb_topic, depth_topic, camera_info_topic, pose_topic, intrinsics
        ),
    )
    run_training(cfg)
