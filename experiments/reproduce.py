"""Reproduce the shipped ``model/cat-lite`` checkpoint with ONE command::

    python experiments/reproduce.py --out model/cat-lite

``--data v2`` (the default), all in ``--work`` (``out/cat-lite-work``) except the
checkpoint and its results:

1. ``catviz synth --split train|val|test`` renders catworld v2 (layout-randomised scenes,
   paired wheeled/legged runs; skipped when already rendered there);
2. a fresh untrained checkpoint (``catviz.cat.presets.offline_preset``: the frozen
   EfficientNet-Lite0 ImageNet encoder + a feature-head segmenter) as ``--init``;
3. seed 0: :func:`catviz.train.commands.run_training` fits the segmenter head on
   ``/gt/semantic`` of the train split over the frozen backbone maps, caches the frozen
   features, then trains the decoder (paired labels, dense masks grown over terrain
   segments, perturbed vectors, bf16 autocast where the CPU has bf16 units, cosine LR;
   validation on the val split) into ``--out``; seeds 1 and 2 train the decoder again
   with seed 0's segmenter into ``<work>/seed-N``;
4. every seed is evaluated on the test split (``catviz eval`` + ground-truth AUROCs) into
   ``<out>/results/seed-N/``, the segmenter benchmark into ``results/segmenter.json``,
   and ``results/summary.md`` / ``summary.json`` hold every seed's numbers, their
   mean ± sd and the timing.

``--data v1`` rebuilds the earlier checkpoint's recipe on the bundled v1 recordings
(classic labels, one seed).
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import catviz  # noqa: F401  first: OpenMP's wait policy, before torch loads it

# isort: split
import torch

from catviz.cat.presets import Preset, offline_preset, save_untrained
from catviz.catalog import BUNDLED_RUNS, RECORDINGS_DIR, split_runs
from catviz.config import ReplayConfig
from catviz.core.atomic import atomic_write_text
from catviz.core.provenance import json_safe
from catviz.eval.heldout import heldout_metrics, markdown_table
from catviz.io.recordings import find_recordings
from catviz.profiles import load_profiles
from catviz.train.commands import RealRuns, RunConfig, run_training
from catviz.train.loop import TrainConfig
from catviz.train.losses import LossConfig
from catviz.train.pretrain import HeadFitConfig, PretrainConfig
from catviz.train.settings import (
    GEOMETRIC_DEMOTION,
    NEGATIVE_SOURCES,
    REAL_CATWORLD_LABELS,
    REAL_NEGATIVES,
    REAL_SHARED_LABELS,
)

EVERY = 2
DECODER_EPOCHS = 6
PRETRAIN_EPOCHS = 10  # the earlier lite CNN's pretraining (unused by the offline preset)
HEAD_EPOCHS = 12
HEAD_VIEWS = 2
V2_TRAIN_SEEDS = 2
V2_EVERY = 4
V2_SEEDS = 3
V2_HEAD_EPOCHS = 8
PERTURB = 0.2
REAL_EVERY = 2  # a 5 Hz real run: 2.5 Hz, as catworld's every 4th frame of 10 Hz
# With --real the encoder sees depth as log metres over [0.5, 80] m: catworld's 10 m
# linear range saturates a street beyond 10 m (docs/real-runs.md).
REAL_DEPTH_RANGE_M = (0.5, 80.0)
DEMOTED_NEGATIVES = 0.8
SEED = 0


def make_labels(runs, root: Path, every: int) -> float:
    """Classic labels of ``runs`` into ``root/<run>/``; returns seconds."""
    from catviz.labels.backends import make_backend
    from catviz.labels.labeler import label_recording

    t0 = time.perf_counter()
    profiles = load_profiles()
    for run in runs:
        s = label_recording(
            run.path,
            root / run.name,
            make_backend("classic"),
            ReplayConfig(profile=run.robot),
            profiles[run.robot],
            every=every,
        )
        print(f"labels {run.name}: {s.frames} frames, {s.flagged} flagged, {s.seconds:.0f} s")
    return time.perf_counter() - t0


def run_catviz(args: list[str]) -> None:
    """``catviz ARGS`` in a fresh interpreter (each stage's memory is given back)."""
    subprocess.run([sys.executable, "-m", "catviz.cli", *args], check=True)


def label_real_args(bag: Path, robot: str, labels_root: Path) -> list[str]:
    """``catviz label BAG --profile ROBOT --out LABELS/<bag>`` (it resumes a finished or
    interrupted run)."""
    return [
        "label",
        str(bag),
        "--profile",
        robot,
        "--out",
        str(labels_root / bag.stem),
        "--no-progress",
    ]


def label_real(bag: Path, robot: str, labels_root: Path) -> float:
    """:func:`label_real_args`, run; returns seconds."""
    t0 = time.perf_counter()
    run_catviz(label_real_args(bag, robot, labels_root))
    return time.perf_counter() - t0


def eval_real_args(ckpt: Path, bag: Path, robot: str, out: Path) -> list[str]:
    """``catviz eval --real BAG`` of ``ckpt`` into ``out``."""
    return [
        "eval",
        "--real",
        str(bag),
        "--real-robot",
        robot,
        "--checkpoint",
        str(ckpt),
        "--out",
        str(out),
        "--no-progress",
    ]


def eval_real(ckpt: Path, bag: Path, robot: str, out: Path) -> dict[str, float]:
    """``catviz eval --real BAG`` of ``ckpt`` (beside the catworld-only checkpoint and
    the position prior) into ``out``; returns each map's within-row AUROC and the
    segmenter's agreement with the depth geometry."""
    run_catviz(eval_real_args(ckpt, bag, robot, out))
    res = json.loads((out / "real.json").read_text())
    got = {
        f"real_within_row_{name.replace(' ', '_')}": float(m["means"]["within_row_auroc"])
        for name, m in res["maps"].items()
        if not name.startswith("log depth")
    }
    for name, seg in res["segmenter"].items():
        got[f"real_segmenter_{name.split()[0]}"] = (seg["ground"] + seg["obstacle"]) / 2
    return got


def synth_split_args(split: str, seeds: int, out: Path) -> list[str]:
    """``catviz synth --split SPLIT --seeds N --out OUT``."""
    return ["synth", "--split", split, "--seeds", str(seeds), "--out", str(out)]


def render_split(split: str, seeds: int, out: Path) -> float:
    """``catviz synth --split SPLIT --seeds N --out OUT`` unless OUT already holds it."""
    manifest = out / "split.json"
    if manifest.is_file() and len(json.loads(manifest.read_text())["seeds"]) == len(
        {r.seed for r in split_runs(split, seeds)}
    ):
        print(f"catworld {split} split already in {out}")
        return 0.0
    t0 = time.perf_counter()
    run_catviz(synth_split_args(split, seeds, out))
    return time.perf_counter() - t0


def v2_preset(args: argparse.Namespace) -> Preset:
    """The untrained model the v2 recipe starts from: the offline preset, reading depth
    on a log scale when a real run is in the data."""
    pre = offline_preset()
    if getattr(args, "real", None) is not None:
        lo, hi = REAL_DEPTH_RANGE_M
        pre.encoder = replace(pre.encoder, depth_scale="log", depth_min_m=lo, depth_max_m=hi)
    return pre


def v2_run_config(
    args: argparse.Namespace,
    splits: dict[str, Path],
    *,
    seed: int,
    out: Path,
    init: Path,
    run_dir: Path,
    pretrain: bool,
    cat_overrides: dict[str, object],
) -> RunConfig:
    """The shipped recipe's training run for one decoder seed. ``pretrain``: fit the
    segmenter head first (seed 0, from an untrained ``init``); otherwise ``init``'s head
    is kept. The Table IV variants (``experiments.table4``) train with exactly
    this budget."""
    real = getattr(args, "real", None)
    return RunConfig(
        recordings=splits["train"],
        val_recordings=splits["val"],
        out=out,
        labels=args.work / "labels" if real else None,
        real=RealRuns(
            [real],
            robot=args.real_robot,
            every=args.real_every,
            negatives=args.real_negatives,
            shared_labels=args.real_shared_labels,
        )
        if real
        else None,
        init=init,
        run_dir=run_dir,
        cache_dir=args.work / "cache",
        every=V2_EVERY,
        pretrain=pretrain,
        head_config=HeadFitConfig(epochs=args.head_epochs, views=1, seed=SEED),
        train_config=TrainConfig(
            epochs=args.epochs,
            batch_size=4,
            seed=seed,
            paired_labels=not args.no_paired_labels,
            perturb_vectors=args.perturb_vectors,
            bf16=args.bf16,
            val_every=args.epochs,
            loss=LossConfig(demoted_negatives=args.demoted_negatives),
            catworld_labels_real_robots=bool(real) and args.real_catworld_labels,
            geometric_demotion=args.geometric_demotion,
        ),
        progress=not args.no_progress,
        threads=args.threads,
        cat_overrides=cat_overrides,
    )


#: Written into ``<out>/results/seed-N/`` once seed N is trained and scored: its numbers,
#: so that a rerun with more seeds, or after an interruption, does not train it again.
SEED_DONE = "seed.json"


def seed_scored(done: Path, ckpt: Path) -> dict[str, float] | None:
    """The numbers a seed was scored with (its :data:`SEED_DONE` file) when its checkpoint
    is still there, else None: an interrupted or extended run (``--seeds 3`` after
    ``--seeds 1``) keeps the seeds it finished instead of training them again."""
    if not (done.is_file() and (ckpt / "model.safetensors").is_file()):
        return None
    # json_safe stored an undefined metric (NaN) as null
    return {k: math.nan if v is None else float(v) for k, v in json.loads(done.read_text()).items()}


def seed_init(seed: int, init: Path, out: Path, head: Path | None) -> Path:
    """The checkpoint a decoder seed starts from: seed 0 from ``init`` (untrained, its head
    fitted first), later seeds from seed 0's ``out`` (its head kept); with ``head``
    (``--head-from``) every seed from that one."""
    if head is not None:
        return head
    return init if seed == 0 else out


def main_v2(args: argparse.Namespace) -> None:
    """catworld v2: layout-randomised seed splits, paired labels, no classic labels.

    Seed 0 is the shipped checkpoint (``--out``); seeds 1.. train the decoder again on
    the same data with seed 0's segmenter head (so the spread is the decoder's: its init,
    the frame order, the pixel samples and the perturbed vectors), into ``<work>/seed-N``.
    Every seed is evaluated on the test split into ``<out>/results/seed-N/``;
    ``<out>/results/summary.md`` gives mean ± sd over the seeds.
    """
    t0 = time.perf_counter()
    work: Path = args.work
    splits = {s: work / "catworld" / s for s in ("train", "val", "test")}
    timing = {
        f"render_{s}": round(render_split(s, n, splits[s]), 1)
        for s, n in (("train", V2_TRAIN_SEEDS), ("val", 1), ("test", 1))
    }
    if args.real is not None:
        timing["label_real"] = round(label_real(args.real, args.real_robot, work / "labels"), 1)
    # --head-from: every seed trains its decoder on that checkpoint's segmenter head (a
    # profile changed, the head has not); otherwise seed 0 fits the head from scratch
    head = args.head_from
    init = head if head is not None else save_untrained(work / "init", v2_preset(args), seed=SEED)
    results = args.out / "results"
    per_seed: dict[int, dict[str, float]] = {}
    for seed in range(args.seeds):
        t_seed = time.perf_counter()
        ckpt = args.out if seed == 0 else work / f"seed-{seed}"
        done = results / f"seed-{seed}" / SEED_DONE
        if (kept := seed_scored(done, ckpt)) is not None:
            per_seed[seed] = kept
            print(f"seed {seed}: trained and scored already ({done})", flush=True)
            continue
        cfg = v2_run_config(
            args,
            splits,
            seed=seed,
            out=ckpt,
            init=seed_init(seed, init, args.out, head),
            run_dir=work / f"run-v2-seed{seed}",
            pretrain=seed == 0 and head is None,
            cat_overrides={"prototype": args.prototype},
        )
        run_training(cfg)
        timing[f"train_seed{seed}"] = round(time.perf_counter() - t_seed, 1)
        t_eval = time.perf_counter()
        # The constant map is the same for every seed: seed 0's eval writes it once.
        prior = splits["train"] if seed == 0 else results / "seed-0" / "constant_map.npy"
        per_seed[seed] = evaluate_v2(ckpt, splits, results / f"seed-{seed}", prior)
        if args.real is not None:
            per_seed[seed] |= eval_real(
                ckpt, args.real, args.real_robot, results / f"seed-{seed}" / "real"
            )
        timing[f"eval_seed{seed}"] = round(time.perf_counter() - t_eval, 1)
        atomic_write_text(done, json.dumps(json_safe(per_seed[seed]), indent=2) + "\n")
        print(f"seed {seed} done at {time.perf_counter() - t0:.0f} s", flush=True)
        if seed == 0:
            shutil.copy(work / "run-v2-seed0" / "curves.csv", args.out / "curves.csv")
    t_seg = time.perf_counter()
    subprocess.run(
        [
            sys.executable,
            "benchmarks/segmenter.py",
            str(args.out),
            "--recordings",
            str(splits["test"]),
            "--every",
            str(V2_EVERY),
            "--json",
            str(results / "segmenter.json"),
        ],
        check=True,
    )
    timing["segmenter_benchmark"] = round(time.perf_counter() - t_seg, 1)
    timing["total"] = round(time.perf_counter() - t0, 1)
    summary = seed_summary(per_seed)
    atomic_write_text(
        results / "summary.json",
        json.dumps(json_safe({"seeds": per_seed, "summary": summary, "timing_s": timing}), indent=2)
        + "\n",
    )
    atomic_write_text(results / "summary.md", summary_markdown(per_seed, summary, timing))
    print(summary_markdown(per_seed, summary, timing))


#: The numbers the capability issue asks for: name -> key of ``catviz eval``'s
#: metrics.json means ("cap/": the capability table, "pp/": paired planned paths).
MUST_SHOW = {
    "dT_legged_only": "cap/cat/legged_only",
    "dT_shared": "cap/cat/shared",
    "vector_only_dT_legged_only": "cap/vector_only/legged_only",
    "vector_only_dT_shared": "cap/vector_only/shared",
    "uniform_dT_legged_only": "cap/uniform_capability/legged_only",
    "uniform_dT_shared": "cap/uniform_capability/shared",
    "planned_emb_w": "pp/cat/emb_w",
    "planned_emb_l": "pp/cat/emb_l",
    "planned_emb_mean": "pp/cat/emb_mean",
    "planned_contrast": "pp/cat/contrast",
    "uniform_planned_emb_mean": "pp/uniform_capability/emb_mean",
    "constant_planned_emb_l": "pp/constant_map/emb_l",
}


def eval_split_args(ckpt: Path, runs: list[Path], out: Path, prior: Path, every: int) -> list[str]:
    """``catviz eval`` of ``ckpt`` on ``runs`` (wheeled runs, then legged) into ``out``."""
    return [
        "eval",
        *[str(p) for p in runs if p.name.endswith("_wheeled")],
        *[str(p) for p in runs if p.name.endswith("_legged")],
        *("--checkpoint", str(ckpt), "--out", str(out), "--every", str(every)),
        *("--prior", str(prior), "--no-progress"),
    ]


def eval_test_split(ckpt: Path, test: Path, out: Path, prior: Path, every: int) -> dict:
    """``catviz eval`` of ``ckpt`` on the test-split runs in ``test`` (wheeled runs, then
    legged) into ``out``, every ``every``-th frame; ``prior``: the constant map's training
    runs or its saved .npy. Returns the pooled means of ``out/metrics.json``."""
    runs = find_recordings(test, allow_test=True)
    run_catviz(eval_split_args(ckpt, runs, out, prior, every))
    return json.loads((out / "metrics.json").read_text())["datasets"][0]["means"]


def evaluate_v2(ckpt: Path, splits: dict[str, Path], out: Path, prior: Path) -> dict[str, float]:
    """:func:`eval_test_split` of ``ckpt`` (capability table, planned paths, Tables
    II/III) plus the ground-truth AUROCs into ``out/heldout_metrics.json``; returns the
    :data:`MUST_SHOW` numbers, the ratios ΔT(legged-only) / ΔT(shared) and the AUROCs."""
    test = find_recordings(splits["test"], allow_test=True)
    means = eval_test_split(ckpt, splits["test"], out, prior, V2_EVERY)
    got = {name: float(means[key]) for name, key in MUST_SHOW.items()}
    for prefix in ("", "vector_only_", "uniform_"):
        lo, shared = got[f"{prefix}dT_legged_only"], got[f"{prefix}dT_shared"]
        got[f"{prefix}ratio"] = lo / shared
        # The plain ratio flips sign and explodes when ΔT(shared) is near 0 from below;
        # how much more legged-only ground moves than shared ground, in either direction:
        got[f"{prefix}selectivity"] = lo / abs(shared)
    metrics = heldout_metrics(ckpt, test, load_profiles(), every=V2_EVERY)
    atomic_write_text(out / "heldout_metrics.json", json.dumps(json_safe(metrics), indent=2) + "\n")
    for p in offline_preset().cat.profile_names:
        if f"gt/{p}/auroc" in metrics:  # catworld has no ground truth for a car
            got[f"gt_auroc_{p}"] = float(metrics[f"gt/{p}/auroc"])
    return got


def seed_summary(per_seed: dict[int, dict[str, float]]) -> dict[str, dict[str, float]]:
    """name -> {"mean", "sd"} over the seeds (sd with ddof 1; 0 for one seed)."""
    import numpy as np

    names = next(iter(per_seed.values())).keys()
    out = {}
    for k in names:
        v = np.array([per_seed[s][k] for s in sorted(per_seed)], float)
        out[k] = {"mean": float(np.mean(v)), "sd": float(np.std(v, ddof=1)) if len(v) > 1 else 0.0}
    return out


def summary_markdown(
    per_seed: dict[int, dict[str, float]],
    summary: dict[str, dict[str, float]],
    timing: dict[str, float],
) -> str:
    """The per-seed numbers and their mean ± sd as a Markdown table."""
    seeds = sorted(per_seed)
    lines = [
        "# cat-lite over decoder seeds (catviz eval on the catworld v2 test split)",
        "",
        "| quantity | " + " | ".join(f"seed {s}" for s in seeds) + " | mean ± sd |",
        "|---|" + "---|" * (len(seeds) + 1),
    ]
    for k, ms in summary.items():
        lines.append(
            f"| {k} | "
            + " | ".join(f"{per_seed[s][k]:.3f}" for s in seeds)
            + f" | {ms['mean']:.3f} ± {ms['sd']:.3f} |"
        )
    lines += ["", "Timing (s): " + ", ".join(f"{k} {v:.0f}" for k, v in timing.items()), ""]
    return "\n".join(lines)


def parser() -> argparse.ArgumentParser:
    """The recipe's options (``experiments.table4`` parses the same ones)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("model/cat-lite"))
    ap.add_argument(
        "--work",
        type=Path,
        default=Path("out/cat-lite-work"),
        help="labels, feature cache, curves and resumable state",
    )
    ap.add_argument("--epochs", type=int, default=DECODER_EPOCHS)
    ap.add_argument("--pretrain-epochs", type=int, default=PRETRAIN_EPOCHS)
    ap.add_argument(
        "--head-epochs",
        type=int,
        default=None,
        help=f"segmenter head epochs (default: v1 {HEAD_EPOCHS}, v2 {V2_HEAD_EPOCHS})",
    )
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--no-progress", action="store_true")
    ap.add_argument(
        "--no-paired-labels",
        action="store_true",
        help="label each frame for its own robot only (the paper's setting)",
    )
    ap.add_argument(
        "--prototype",
        choices=("per-robot", "shared"),
        default="per-robot",
        help="v2: per-robot prototypes (the paper) or one tied prototype",
    )
    ap.add_argument(
        "--seeds",
        type=int,
        default=V2_SEEDS,
        help="v2: decoder seeds to train and evaluate (seed 0 is --out)",
    )
    ap.add_argument(
        "--perturb-vectors",
        type=float,
        default=PERTURB,
        help="v2: probability of a random vector per step and profile",
    )
    ap.add_argument(
        "--demoted-negatives",
        type=float,
        default=DEMOTED_NEGATIVES,
        help="v2: share of the negative samples drawn from demoted pixels",
    )
    ap.add_argument(
        "--bf16",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="v2: decoder forward under bfloat16 autocast (default: on where the CPU has "
        "bf16 units, AMX or AVX512-BF16, which the shipped seeds had; elsewhere bf16 is "
        "emulated and ~9x slower than float32, so off)",
    )
    ap.add_argument(
        "--real",
        type=Path,
        default=None,
        help="v2: also learn from this real recording (its route labels the decoder, its "
        "depth geometry the segmenter head; the last quarter of its route is held out "
        "and scored by `catviz eval --real`)",
    )
    ap.add_argument("--real-robot", default="car", help="the profile that drove --real")
    ap.add_argument(
        "--real-every", type=int, default=REAL_EVERY, help="keep every N-th frame of --real"
    )
    ap.add_argument(
        "--real-negatives",
        choices=NEGATIVE_SOURCES,
        default=REAL_NEGATIVES,
        help="where a --real frame's negative pixels come from",
    )
    ap.add_argument(
        "--real-shared-labels",
        action=argparse.BooleanOptionalAction,
        default=REAL_SHARED_LABELS,
        help="the --real route labels every profile, not only --real-robot's",
    )
    ap.add_argument(
        "--real-catworld-labels",
        action=argparse.BooleanOptionalAction,
        default=REAL_CATWORLD_LABELS,
        help="--real-robot also learns on catworld frames, as a profile without recordings",
    )
    ap.add_argument(
        "--geometric-demotion",
        action=argparse.BooleanOptionalAction,
        default=GEOMETRIC_DEMOTION,
        help="a profile without recordings also demotes route pixels too stepped or steep "
        "for it (from the frame's depth)",
    )
    ap.add_argument(
        "--head-from",
        type=Path,
        default=None,
        help="v2: train every seed's decoder on this checkpoint's segmenter head instead "
        "of fitting one (e.g. after a profile vector changed; the head does not read them)",
    )
    ap.add_argument(
        "--data",
        choices=("v1", "v2"),
        default="v2",
        help="v1: the bundled recordings; v2: catworld v2 seed splits rendered into --work",
    )
    return ap


def resolve_bf16(args: argparse.Namespace) -> None:
    """``--bf16`` not given: on where it is fast (:func:`catviz.train.loop.bf16_is_fast`
    on the CPU, where the recipe trains); says which."""
    from catviz.train.loop import bf16_is_fast

    if args.bf16 is None:
        args.bf16 = bf16_is_fast(torch.device("cpu"))
        has = "under bf16 autocast: this CPU has" if args.bf16 else "in float32: this CPU has no"
        print(f"decoder training {has} bf16 units (--bf16 / --no-bf16 to choose)", flush=True)


def parse_after_reproduce(
    ap: argparse.ArgumentParser, argv: list[str] | None
) -> tuple[argparse.Namespace, dict[str, Path]]:
    """Options of an experiment that builds on reproduce's work folder (``ap``:
    :func:`parser` plus its own): bf16 resolved, v2 head epochs, torch threads set.
    Exits naming the reproduce command when the catworld splits in ``--work`` or the
    shipped ``results/seed-0/constant_map.npy`` are missing. Returns (args, splits)."""
    args = ap.parse_args(argv)
    resolve_bf16(args)
    args.head_epochs = args.head_epochs or V2_HEAD_EPOCHS
    torch.set_num_threads(args.threads)
    splits = {s: args.work / "catworld" / s for s in ("train", "val", "test")}
    prior = args.out / "results" / "seed-0" / "constant_map.npy"
    missing = [str(p) for p in (*splits.values(), prior) if not p.exists()]
    if missing:
        sys.exit(
            f"error: {', '.join(missing)} missing: run `python "
            f"experiments/reproduce.py --out {args.out} --work {args.work}` first"
        )
    return args, splits


def main(argv: list[str] | None = None) -> None:
    args = parser().parse_args(argv)
    if args.head_epochs is None:
        args.head_epochs = V2_HEAD_EPOCHS if args.data == "v2" else HEAD_EPOCHS
    torch.set_num_threads(args.threads)
    if args.data == "v2":
        resolve_bf16(args)
        main_v2(args)
        return
    t0 = time.perf_counter()
    work: Path = args.work
    train_runs = [r for r in BUNDLED_RUNS if r.split == "train"]
    test_runs = [r for r in BUNDLED_RUNS if r.split == "test"]
    label_s = make_labels(train_runs, work / "labels", EVERY)
    init = save_untrained(work / "init", v2_preset(args), seed=SEED)
    cfg = RunConfig(
        recordings=RECORDINGS_DIR,
        out=args.out,
        labels=work / "labels",
        init=init,
        run_dir=work / "run",
        cache_dir=work / "cache",
        every=EVERY,
        val_fraction=0.3,
        pretrain=True,
        pretrain_config=PretrainConfig(epochs=args.pretrain_epochs, seed=SEED),
        head_config=HeadFitConfig(epochs=args.head_epochs, views=HEAD_VIEWS, seed=SEED),
        train_config=TrainConfig(
            epochs=args.epochs, batch_size=4, seed=SEED, paired_labels=not args.no_paired_labels
        ),
        progress=not args.no_progress,
        threads=args.threads,
    )
    run_training(cfg)
    train_s = time.perf_counter() - t0
    # held-out: labels of the test runs are made only to score the label backend
    test_label_s = make_labels(test_runs, work / "labels-test", EVERY)
    metrics = heldout_metrics(
        args.out,
        [r.path for r in test_runs],
        load_profiles(),
        every=EVERY,
        labels_root=work / "labels-test",
    )
    metrics["timing_s"] = {
        "train_labels": round(label_s, 1),
        "labels_pretrain_decoder": round(train_s, 1),
        "test_labels": round(test_label_s, 1),
        "total": round(time.perf_counter() - t0, 1),
    }
    atomic_write_text(
        args.out / "heldout_metrics.json", json.dumps(json_safe(metrics), indent=2) + "\n"
    )
    shutil.copy(work / "run" / "curves.csv", args.out / "curves.csv")
    print(markdown_table(metrics, offline_preset().cat.profile_names))
    print(f"total {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    # run as a file (`python experiments/X.py`): the checkout's root on the path, so the
    # scripts import each other as experiments.* (as the tests do)
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    main()
