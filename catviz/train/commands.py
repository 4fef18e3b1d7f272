"""``catviz train``: train a CAT checkpoint from recordings and their labels.

The command's options are in :mod:`catviz.cli.train` (kept light so the CLI starts
fast); this module does the work (:func:`run_training`). Examples::

    catviz train --recordings recordings/ --labels labels/ --out model/my-cat
    catviz train --recordings recordings/ --labels labels/ --out model/my-cat --pretrain-lite
    catviz train ... --resume                       # continue after the last saved epoch
    torchrun --nproc-per-node 2 $(which catviz) train ...   # DDP: a GPU per process
                                                            # (NCCL), or CPU processes (gloo)

The frozen encoder and segmenter (and the decoder's dims) come from ``--init`` (default
the shipped ``model/cat-lite``; a DINOv3/CLIPSeg checkpoint works the same way); the
decoder and prototypes start from a seeded random init. ``--pretrain-lite`` first trains
a fresh lite encoder and lite segmenter on the recordings' ``/gt/semantic`` (catworld).
Held-out recordings (``catviz.catalog.TEST_SPLIT``) are never trained on.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import torch

from catviz.cat.checkpoint import save_pretrained
from catviz.cat.inference import CATRunner
from catviz.cat.model import CATModel, count_trainable_parameters
from catviz.config import ReplayConfig
from catviz.core.assets import CATWORLD_CHECKPOINT
from catviz.core.errors import CatvizError
from catviz.core.provenance import command_line, git_commit, json_safe, portable_path
from catviz.io.holdout import (
    DEFAULT_GAP_M,
    DEFAULT_HOLDOUT_FRACTION,
    FrameFilter,
    role_filter,
    route_holdout,
)
from catviz.io.index import index_recording
from catviz.io.recordings import find_recordings
from catviz.perception.encoders import EfficientNetEncoder
from catviz.profiles import DEFAULT_PROFILES_PATH, RobotProfile, load_profiles
from catviz.train.dataset import (
    RecordingData,
    labels_reader,
    load_recording,
    split_frames,
    validation_frames,
)
from catviz.train.loop import TrainConfig, TrainData, train
from catviz.train.pretrain import (
    HeadFitConfig,
    PretrainConfig,
    concat_frames,
    fit_head_segmenter,
    load_geometry_frames,
    load_semantic_frames,
    pretrain_lite,
    semantic_miou,
)
from catviz.train.settings import (
    DENSE_FALLBACK,
    EVERY,
    REAL_NEGATIVES,
    REAL_SHARED_LABELS,
    VAL_FRACTION,
)


def default_cache_dir() -> Path:
    """``$XDG_CACHE_HOME/catviz/features`` (``~/.cache/catviz/features``)."""
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "catviz" / "features"


@dataclass
class RealRuns:
    """Recordings of a real robot, trained on beside catworld: no class ground truth, so
    the segmenter head learns from their depth geometry (ground / obstacle sets) and the
    decoder from the robot's own route (its labels from ``--labels``, else the fallback).

    robot: the profile that drove them (``car`` for the KITTI street). every: keep every
    N-th frame. holdout: the last share of each route that is never trained on (kept for
    ``catviz eval --real``; None: train on all of it), with ``gap_m`` metres of route
    before it left out too (:mod:`catviz.io.holdout`). negatives: where negative pixels
    come from (:data:`catviz.train.settings.NEGATIVE_SOURCES`). shared_labels: the route
    labels every profile, not only ``robot`` (no paired runs exist on a real street).
    """

    paths: list[Path]
    robot: str = "car"
    every: int = 1
    holdout: float | None = DEFAULT_HOLDOUT_FRACTION
    gap_m: float = DEFAULT_GAP_M
    negatives: str = REAL_NEGATIVES  # one of catviz.train.settings.NEGATIVE_SOURCES
    # True: the route labels every profile (each vector demoting what it cannot cross);
    # False: only ``robot`` and the profiles without recordings learn from these frames.
    shared_labels: bool = REAL_SHARED_LABELS


@dataclass
class RunConfig:
    """One training run: data, model source, hyperparameters and where things go.

    run_dir: curves (``curves.csv``, ``steps.csv``) and the resumable state
    (``train_state/``); defaults to ``out``. every: keep every N-th frame (neighbouring
    frames at 10 Hz are near duplicates). pretrain: run the lite pretraining first.
    val_recordings: separate validation recordings (catworld's val seeds: other layouts);
    when given, every frame of ``recordings`` is a training frame and ``val_fraction`` is
    not used. dense_fallback: the dense mask of a frame without a label
    (:data:`catviz.train.dataset.DENSE_FALLBACKS`).
    """

    recordings: Path | None
    out: Path
    labels: Path | None = None
    real: RealRuns | None = None
    dense_fallback: str = DENSE_FALLBACK
    init: Path = CATWORLD_CHECKPOINT
    profiles_file: Path = DEFAULT_PROFILES_PATH
    run_dir: Path | None = None
    cache_dir: Path | None = field(default_factory=default_cache_dir)
    every: int = EVERY
    val_fraction: float = VAL_FRACTION
    val_recordings: Path | None = None
    pretrain: bool = False
    pretrain_config: PretrainConfig = field(default_factory=PretrainConfig)
    head_config: HeadFitConfig = field(default_factory=HeadFitConfig)
    train_config: TrainConfig = field(default_factory=TrainConfig)
    resume: bool = False
    progress: bool = True
    threads: int | None = None
    # "auto": one CUDA GPU per process when there are GPUs (torchrun: LOCAL_RANK's), else
    # the CPU; "cuda" insists on a GPU; "cpu".
    device: str = "auto"
    # CATConfig fields to change from --init's (the ablation variants: conditioning,
    # prototype, num_prototypes); empty = the init checkpoint's architecture.
    cat_overrides: dict[str, Any] = field(default_factory=dict)
    # How the recordings are read: topics, intrinsics, sync (--config and its flags).
    recording: ReplayConfig = field(default_factory=ReplayConfig)


def resolve_device(requested: str) -> torch.device:
    """The training device: "cpu", "cuda" (this process's GPU: LOCAL_RANK under
    torchrun) or "auto" (a GPU when there is one, else the CPU)."""
    if requested not in ("auto", "cpu", "cuda"):
        raise CatvizError(f"--device {requested!r}: choose auto, cpu or cuda")
    if requested == "cpu" or (requested == "auto" and not torch.cuda.is_available()):
        return torch.device("cpu")
    if not torch.cuda.is_available():
        raise CatvizError(
            "--device cuda: torch sees no CUDA GPU (torch "
            f"{torch.__version__}); use --device cpu or a CUDA build of torch"
        )
    local = int(os.environ.get("LOCAL_RANK", "0"))
    if local >= torch.cuda.device_count():
        raise CatvizError(
            f"LOCAL_RANK {local} but only {torch.cuda.device_count()} GPUs; "
            "launch at most one process per GPU"
        )
    return torch.device("cuda", local)


def backend_for(device: torch.device) -> str:
    """The process-group backend for a device: NCCL between GPUs, gloo on the CPU."""
    return "nccl" if device.type == "cuda" else "gloo"


def _init_distributed(device: torch.device) -> bool:
    """Initialise the process group when launched by torchrun (WORLD_SIZE > 1)."""
    import torch.distributed as dist

    if int(os.environ.get("WORLD_SIZE", "1")) <= 1 or dist.is_initialized():
        return False
    if device.type == "cuda":
        torch.cuda.set_device(device)
    dist.init_process_group(backend_for(device))
    return True


def real_filters(
    real: RealRuns | None,
    config: ReplayConfig,
    profiles: dict[str, RobotProfile],
    say: Callable[[str], None],
) -> dict[Path, FrameFilter | None]:
    """Each real recording and the frames of it that train (None: all of them)."""
    if real is None:
        return {}
    if real.robot not in profiles:
        raise CatvizError(
            f"--real-robot {real.robot!r} is not a profile; known: {', '.join(profiles)}"
        )
    out: dict[Path, FrameFilter | None] = {}
    for path in real.paths:
        if real.holdout is None:
            out[Path(path)] = None
            say(f"real recording {Path(path).name}: every frame trains (no hold-out)")
            continue
        index = index_recording(Path(path), config)
        split = route_holdout(index, real.holdout, real.gap_m)
        out[Path(path)] = role_filter(split, "train")
        say(f"real recording {Path(path).name} ({real.robot}): {split.describe(index.start_ns)}")
    return out


def run_training(cfg: RunConfig, log=print) -> dict[str, Any]:
    """Everything ``catviz train`` does; returns the provenance written to the checkpoint."""
    import torch.distributed as dist

    t_start = time.perf_counter()
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    device = resolve_device(cfg.device)
    started_dist = _init_distributed(device)
    rank = dist.get_rank() if dist.is_initialized() else 0
    say = log if rank == 0 else (lambda s: None)
    try:
        profiles = load_profiles(cfg.profiles_file)
        if cfg.recordings is None and not (cfg.real and cfg.real.paths):
            raise CatvizError("nothing to train on: give --recordings and/or --real")
        paths = find_recordings(cfg.recordings) if cfg.recordings is not None else []
        if paths:
            say(f"training recordings: {', '.join(p.name for p in paths)}")
        real_keep = real_filters(cfg.real, cfg.recording, profiles, say)
        val_paths = find_recordings(cfg.val_recordings) if cfg.val_recordings else []
        if val_paths:
            say(f"validation recordings: {', '.join(p.name for p in val_paths)}")
        vf = 0.0 if val_paths else cfg.val_fraction
        runner = CATRunner.from_checkpoint(cfg.init)
        enc, seg = runner.encoder, runner.segmenter
        cat_cfg = replace(runner.model.config.with_profiles(profiles), **cfg.cat_overrides)
        provenance: dict[str, Any] = {
            "trained": True,
            "commit": git_commit(),
            "command": command_line(),
            "init": portable_path(cfg.init),
        }
        if cfg.pretrain:
            if dist.is_initialized():
                raise CatvizError(
                    "--pretrain-lite runs in one process; pretrain first, then "
                    "launch torchrun with --init on its checkpoint"
                )
            kinds = (enc.config.kind, seg.config.kind)
            if kinds not in (("lite", "lite"), ("efficientnet", "head")):
                raise CatvizError(
                    f"--pretrain-lite needs an --init checkpoint with the lite "
                    f"encoder + segmenter or EfficientNet + head segmenter; "
                    f"{cfg.init} has {kinds[0]} + {kinds[1]}"
                )

            def is_train(name: str, i: int, n: int) -> bool:
                return i >= math.ceil(n * vf)  # the same split as split_frames

            frames = load_semantic_frames(
                paths, profiles, enc.config, cfg.every, is_train, config=cfg.recording
            )
            if cfg.real is not None:
                real_frames = [
                    load_geometry_frames(
                        [path],
                        profiles[cfg.real.robot],
                        enc.config,
                        cfg.real.every,
                        keep,
                        config=cfg.recording,
                    )
                    for path, keep in real_keep.items()
                ]
                say(
                    f"segmenter targets from depth geometry on "
                    f"{sum(len(f) for f in real_frames)} real frames"
                )
                frames = concat_frames(frames, *real_frames)
            val = (
                load_semantic_frames(
                    val_paths, profiles, enc.config, cfg.every, config=cfg.recording
                )
                if val_paths
                else load_semantic_frames(
                    paths,
                    profiles,
                    enc.config,
                    cfg.every,
                    lambda name, i, n: not is_train(name, i, n),
                    config=cfg.recording,
                )
            )
            if kinds == ("efficientnet", "head"):
                say(
                    f"fitting the segmenter head on the frozen EfficientNet-Lite0 maps of "
                    f"{len(frames)} frames ({len(val)} validation)"
                )
                assert isinstance(enc, EfficientNetEncoder)  # what kind "efficientnet" builds
                fit = fit_head_segmenter(frames, enc, seg.config, cfg.head_config, val, log=say)
                seg = fit.segmenter
                provenance["pretrain"] = {
                    "config": cfg.head_config.to_dict(),
                    "frames": len(frames),
                    "seconds": round(fit.seconds, 1),
                    "history": fit.history,
                    "val": fit.val,
                }
            else:
                say(
                    f"pretraining the lite encoder + segmenter on {len(frames)} frames "
                    f"({len(val)} validation)"
                )
                pre = pretrain_lite(
                    frames, enc.config, seg.config, cfg.pretrain_config, val, log=say
                )
                enc, seg = pre.encoder, pre.segmenter
                provenance["pretrain"] = {
                    "config": cfg.pretrain_config.to_dict(),
                    "frames": len(frames),
                    "seconds": round(pre.seconds, 1),
                    "history": pre.history,
                    "val": semantic_miou(seg, val),
                }
        reader = labels_reader(cfg.labels)

        def load(path: Path) -> RecordingData:
            return load_recording(
                path,
                profiles=profiles,
                encoder=enc,
                segmenter=seg,
                cache_dir=cfg.cache_dir,
                out_size=cat_cfg.out_size,
                dense_reader=reader,
                every=cfg.every,
                dense_fallback=cfg.dense_fallback,
                log=say,
                config=cfg.recording,
                geometry=cfg.train_config.geometric_demotion,
            )

        recs = [load(p) for p in paths]
        for path, keep in real_keep.items():
            assert cfg.real is not None  # real_keep is empty without it
            recs.append(
                load_recording(
                    path,
                    profiles=profiles,
                    encoder=enc,
                    segmenter=seg,
                    cache_dir=cfg.cache_dir,
                    out_size=cat_cfg.out_size,
                    dense_reader=reader,
                    every=cfg.real.every,
                    dense_fallback=cfg.dense_fallback,
                    log=say,
                    config=cfg.recording,
                    robot=cfg.real.robot,
                    keep=keep,
                    shared_labels=cfg.real.shared_labels,
                    negatives=cfg.real.negatives,
                    # a monocular depth estimate cannot tell a 3 cm step: no geometry
                    geometry=False,
                )
            )
        train_refs, val_refs = split_frames(recs, vf)
        if val_paths:
            val_recs = [load(p) for p in val_paths]
            val_refs = validation_frames(val_recs, len(recs), sum(len(r) for r in recs))
            recs = recs + val_recs
        data = TrainData(recs, train_refs, val_refs)
        dense = {r.name: r.dense_source for r in recs}
        n_fallback = sum(d.get(cfg.dense_fallback, 0) for d in dense.values())
        if n_fallback:
            stand_in = (
                "route grown over the segmenter's segments"
                if cfg.dense_fallback == "segments"
                else "buffered trajectory"
            )
            say(
                f"note: {n_fallback} frames have no dense label; their {stand_in} is the "
                "dense mask" + ("" if cfg.labels else " (no --labels given)")
            )
        torch.manual_seed(cfg.train_config.seed)
        model = CATModel(cat_cfg).to(device)
        say(
            f"{len(train_refs)} training / {len(val_refs)} validation frames, profiles "
            f"{', '.join(cat_cfg.profile_names)} (with recordings: "
            f"{', '.join(sorted(data.robots))}); {count_trainable_parameters(model):,} "
            f"trainable parameters, on {device}"
        )
        run_dir = cfg.run_dir or cfg.out
        result = train(
            model,
            data,
            cfg.train_config,
            run_dir,
            resume=cfg.resume,
            progress=cfg.progress,
            log=say,
        )
        provenance.update(
            {
                "data": {
                    "recordings": [r.name for r in recs],
                    "robots": {r.name: r.robot for r in recs},
                    "every": cfg.every,
                    "val_fraction": vf,
                    "val_recordings": [p.name for p in val_paths],
                    "train_frames": len(train_refs),
                    "val_frames": len(val_refs),
                    "dense_masks": dense,
                    "labels": portable_path(cfg.labels) if cfg.labels else None,
                    "real": None
                    if cfg.real is None
                    else {
                        "recordings": [portable_path(p) for p in cfg.real.paths],
                        "robot": cfg.real.robot,
                        "every": cfg.real.every,
                        "holdout": cfg.real.holdout,
                        "gap_m": cfg.real.gap_m,
                        "negatives": cfg.real.negatives,
                        "shared_labels": cfg.real.shared_labels,
                    },
                },
                "train": {
                    "config": cfg.train_config.to_dict(),
                    "steps": result.steps,
                    "seconds": round(result.seconds, 1),
                    "final": result.history["epochs"][-1] if result.history["epochs"] else {},
                },
                "device": str(device),
                "world_size": dist.get_world_size() if dist.is_initialized() else 1,
                "seconds_total": round(time.perf_counter() - t_start, 1),
            }
        )
        if rank == 0:
            save_pretrained(
                cfg.out,
                result.model.cpu(),
                enc.config,
                seg.config,
                encoder=enc,
                segmenter=seg,
                class_names=runner.class_names,
                provenance=json_safe(provenance),
            )
            say(f"wrote {cfg.out} in {time.perf_counter() - t_start:.0f} s")
        return provenance
    finally:
        if started_dist:
            dist.destroy_process_group()
