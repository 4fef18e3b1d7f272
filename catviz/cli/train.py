"""``catviz train``: the options, so the CLI starts fast; the work is
:func:`catviz.train.request.train_checkpoint` (torch, the model and the data pipeline
are imported when the command runs, not when ``catviz --help`` or another command
starts)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from catviz.cli import options as opts
from catviz.core.assets import CATWORLD_CHECKPOINT
from catviz.io.holdout import DEFAULT_GAP_M, DEFAULT_HOLDOUT_FRACTION
from catviz.train.settings import (
    DENSE_FALLBACK,
    EVERY,
    GEOMETRIC_DEMOTION,
    REAL_CATWORLD_LABELS,
    REAL_NEGATIVES,
    REAL_SHARED_LABELS,
    VAL_FRACTION,
    TrainConfig,
)

DEFAULT_INIT = CATWORLD_CHECKPOINT
_T = TrainConfig()  # every option's default is read from the dataclasses, never retyped


def train(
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
    real_robot: opts.RealRobotOpt = "car",
    real_every: Annotated[
        int, typer.Option("--real-every", min=1, help="Keep every N-th frame of --real.")
    ] = 1,
    hold_out_route: opts.HoldOutRouteOpt = DEFAULT_HOLDOUT_FRACTION,
    hold_out_gap: opts.HoldOutGapOpt = DEFAULT_GAP_M,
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
    real_catworld_labels: Annotated[
        bool,
        typer.Option(
            "--real-catworld-labels/--no-real-catworld-labels",
            help="Whether --real-robot also learns on catworld frames, as a profile without "
            "recordings does (each frame's route, its vector demoting what it cannot cross); "
            "without it that profile has no label on any catworld frame.",
        ),
    ] = REAL_CATWORLD_LABELS,
    geometric_demotion: Annotated[
        bool,
        typer.Option(
            "--geometric-demotion/--no-geometric-demotion",
            help="Whether a profile without recordings also demotes the route pixels of a "
            "catworld frame whose step or slope (from its depth) exceeds the profile's "
            "max_step_m / max_slope_deg, as its vector demotes classes.",
        ),
    ] = GEOMETRIC_DEMOTION,
    labels: opts.LabelsRootOpt = None,
    dense_fallback: Annotated[
        str,
        typer.Option(
            "--dense-fallback",
            help="Dense mask of a frame without a label: 'segments' (the "
            "route grown over the segmenter's terrain segments) or "
            "'buffered-trajectory'.",
        ),
    ] = DENSE_FALLBACK,
    init: opts.InitOpt = DEFAULT_INIT,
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
    profiles_file: opts.ProfilesFileOpt = None,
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
    threads: opts.ThreadsOpt = None,
    progress: opts.ProgressOpt = True,
    config_file: opts.ConfigOpt = None,
    rgb_topic: opts.RgbOpt = None,
    depth_topic: opts.DepthOpt = None,
    camera_info_topic: opts.InfoOpt = None,
    pose_topic: opts.PoseOpt = None,
    intrinsics: opts.IntrinsicsOpt = None,
) -> None:
    """Train a CAT checkpoint: InfoNCE against per-robot prototypes (paper III-C)."""
    from catviz.train.request import TrainRequest, train_checkpoint

    train_checkpoint(
        TrainRequest(
            out=out,
            recordings=recordings,
            real=real,
            real_robot=real_robot,
            real_every=real_every,
            hold_out_route=hold_out_route,
            hold_out_gap=hold_out_gap,
            real_negatives=real_negatives,
            real_shared_labels=real_shared_labels,
            real_catworld_labels=real_catworld_labels,
            geometric_demotion=geometric_demotion,
            labels=labels,
            dense_fallback=dense_fallback,
            init=init,
            pretrain_lite=pretrain_lite,
            epochs=epochs,
            batch_size=batch_size,
            lr=lr,
            weight_decay=weight_decay,
            pretrain_epochs=pretrain_epochs,
            no_paired_labels=no_paired_labels,
            perturb_vectors=perturb_vectors,
            demoted_negatives=demoted_negatives,
            bf16=bf16,
            lr_schedule=lr_schedule,
            val_every=val_every,
            seed=seed,
            every=every,
            val_fraction=val_fraction,
            val_recordings=val_recordings,
            profiles_file=profiles_file,
            cache_dir=cache_dir,
            run_dir=run_dir,
            resume=resume,
            device=device,
            threads=threads,
            progress=progress,
            config=opts.recording_config(
                config_file, rgb_topic, depth_topic, camera_info_topic, pose_topic, intrinsics
            ),
        )
    )
