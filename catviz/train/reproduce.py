"""Reproduce the shipped ``model/cat-lite`` checkpoint with ONE command::

    python -m catviz.train.reproduce --out model/cat-lite

Steps (all on the catworld TRAINING runs; the held-out ``rocky-passage_*`` runs are
touched only by the evaluation at the end):

1. ``classic`` labels (GrabCut + optical flow, :mod:`catviz.labels`) of every training
   run, every 2nd frame, into ``<work>/labels/`` (resumes if already there);
2. a fresh untrained checkpoint (``catviz.cat.presets.offline_preset``: the frozen
   EfficientNet-Lite0 ImageNet encoder + a feature-head segmenter) as ``--init``;
3. :func:`catviz.train.commands.run_training` with ``--pretrain-lite``: the segmenter
   head fitted on ``/gt/semantic`` over the frozen backbone maps, frozen features
   cached, then the CAT decoder with the InfoNCE objective on trajectory + classic
   masks, 70/30 train/validation split;
4. held-out evaluation (:mod:`catviz.train.evaluate`) on the test split, with its own
   classic labels for the label-IoU line, written to ``<out>/heldout_metrics.json``;
   curves are copied to ``<out>/curves.csv``.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

import torch

from catviz.cat.presets import offline_preset, save_untrained
from catviz.config import ReplayConfig
from catviz.profiles import load_profiles
from catviz.synth import BUNDLED_RUNS, RECORDINGS_DIR, split_runs
from catviz.train.commands import RunConfig, json_safe, run_training
from catviz.train.dataset import find_recordings
from catviz.train.evaluate import evaluate_recordings, markdown_table
from catviz.train.loop import TrainConfig
from catviz.train.pretrain import HeadFitConfig, PretrainConfig

EVERY = 2
DECODER_EPOCHS = 6
PRETRAIN_EPOCHS = 10  # the earlier lite CNN's pretraining (unused by the offline preset)
HEAD_EPOCHS = 12
HEAD_VIEWS = 2
V2_TRAIN_SEEDS = 2
V2_EVERY = 4
SEED = 0


def make_labels(runs, root: Path, every: int) -> float:
    """Classic labels of ``runs`` into ``root/<run>/``; returns seconds."""
    from catviz.labels.backends import make_backend
    from catviz.labels.labeler import label_recording

    t0 = time.perf_counter()
    profiles = load_profiles()
    for run in runs:
        s = label_recording(run.path, root / run.name, make_backend("classic"),
                            ReplayConfig(profile=run.robot), profiles[run.robot], every=every)
        print(f"labels {run.name}: {s.frames} frames, {s.flagged} flagged, "
              f"{s.seconds:.0f} s")
    return time.perf_counter() - t0


def render_split(split: str, seeds: int, out: Path) -> float:
    """``catviz synth --split SPLIT --seeds N --out OUT`` unless OUT already holds it."""
    manifest = out / "split.json"
    if manifest.is_file() and len(json.loads(manifest.read_text())["seeds"]) == \
            len({r.seed for r in split_runs(split, seeds)}):
        print(f"catworld {split} split already in {out}")
        return 0.0
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "catviz.cli", "synth", "--split", split,
                    "--seeds", str(seeds), "--out", str(out)], check=True)
    return time.perf_counter() - t0


def main_v2(args: argparse.Namespace) -> None:
    """catworld v2: layout-randomised seed splits, paired labels, no classic labels."""
    t0 = time.perf_counter()
    work: Path = args.work
    render_s = {s: render_split(s, n, work / "catworld" / s)
                for s, n in (("train", V2_TRAIN_SEEDS), ("val", 1), ("test", 1))}
    init = save_untrained(work / "init", offline_preset(), seed=SEED)
    cfg = RunConfig(
        recordings=work / "catworld" / "train", val_recordings=work / "catworld" / "val",
        out=args.out, labels=None, init=init, run_dir=work / f"run-v2-{args.prototype}",
        cache_dir=work / "cache", every=V2_EVERY, pretrain=True,
        head_config=HeadFitConfig(epochs=args.head_epochs, views=1, seed=SEED),
        train_config=TrainConfig(epochs=args.epochs, batch_size=4, seed=SEED,
                                 paired_labels=not args.no_paired_labels),
        progress=not args.no_progress, threads=args.threads,
        cat_overrides={"prototype": args.prototype})
    run_training(cfg)
    train_s = time.perf_counter() - t0 - sum(render_s.values())
    test = find_recordings(work / "catworld" / "test", allow_test=True)
    metrics = evaluate_recordings(args.out, test, load_profiles(), every=V2_EVERY)
    metrics["timing_s"] = {**{f"render_{k}": round(v, 1) for k, v in render_s.items()},
                           "pretrain_decoder": round(train_s, 1),
                           "total": round(time.perf_counter() - t0, 1)}
    (args.out / "heldout_metrics.json").write_text(json.dumps(json_safe(metrics), indent=2)
                                                   + "\n")
    shutil.copy(work / f"run-v2-{args.prototype}" / "curves.csv", args.out / "curves.csv")
    print(markdown_table(metrics, offline_preset().cat.profile_names))
    print(f"total {time.perf_counter() - t0:.0f} s")


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("model/cat-lite"))
    ap.add_argument("--work", type=Path, default=Path("out/cat-lite-work"),
                    help="labels, feature cache, curves and resumable state")
    ap.add_argument("--epochs", type=int, default=DECODER_EPOCHS)
    ap.add_argument("--pretrain-epochs", type=int, default=PRETRAIN_EPOCHS)
    ap.add_argument("--head-epochs", type=int, default=HEAD_EPOCHS)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--no-progress", action="store_true")
    ap.add_argument("--no-paired-labels", action="store_true",
                    help="label each frame for its own robot only (the paper's setting)")
    ap.add_argument("--prototype", choices=("per-robot", "shared"), default="per-robot",
                    help="v2: per-robot prototypes (the paper) or one tied prototype")
    ap.add_argument("--data", choices=("v1", "v2"), default="v1",
                    help="v1: the bundled recordings; v2: catworld v2 seed splits rendered "
                         "into --work")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    if args.data == "v2":
        main_v2(args)
        return
    t0 = time.perf_counter()
    work: Path = args.work
    train_runs = [r for r in BUNDLED_RUNS if r.split == "train"]
    test_runs = [r for r in BUNDLED_RUNS if r.split == "test"]
    label_s = make_labels(train_runs, work / "labels", EVERY)
    init = save_untrained(work / "init", offline_preset(), seed=SEED)
    cfg = RunConfig(
        recordings=RECORDINGS_DIR, out=args.out, labels=work / "labels", init=init,
        run_dir=work / "run", cache_dir=work / "cache", every=EVERY, val_fraction=0.3,
        pretrain=True, pretrain_config=PretrainConfig(epochs=args.pretrain_epochs, seed=SEED),
        head_config=HeadFitConfig(epochs=args.head_epochs, views=HEAD_VIEWS, seed=SEED),
        train_config=TrainConfig(epochs=args.epochs, batch_size=4, seed=SEED,
                                 paired_labels=not args.no_paired_labels),
        progress=not args.no_progress, threads=args.threads)
    run_training(cfg)
    train_s = time.perf_counter() - t0
    # held-out: labels of the test runs are made only to score the label backend
    test_label_s = make_labels(test_runs, work / "labels-test", EVERY)
    metrics = evaluate_recordings(args.out, [r.path for r in test_runs], load_profiles(),
                                  every=EVERY, labels_root=work / "labels-test")
    metrics["timing_s"] = {"train_labels": round(label_s, 1),
                           "labels_pretrain_decoder": round(train_s, 1),
                           "test_labels": round(test_label_s, 1),
                           "total": round(time.perf_counter() - t0, 1)}
    (args.out / "heldout_metrics.json").write_text(json.dumps(json_safe(metrics), indent=2)
                                                   + "\n")
    shutil.copy(work / "run" / "curves.csv", args.out / "curves.csv")
    print(markdown_table(metrics, offline_preset().cat.profile_names))
    print(f"total {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
