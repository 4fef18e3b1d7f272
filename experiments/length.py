"""Training length: does the shipped budget (6 epochs, 468 decoder steps) train the
decoder to convergence, or would thousands of steps do better? ::

    python experiments/length.py --epochs 24 --seed 1 --work out/cat-lite-work

Trains one decoder seed with the shipped recipe (``experiments.reproduce``'s
options and :func:`~experiments.reproduce.v2_run_config`) for ``--epochs`` epochs,
the cosine learning rate decaying over all of them, from the shipped checkpoint's
segmenter head as seeds 1 and 2 were; validates every ``--val-every`` epochs; then scores
the checkpoint on the test split exactly as the shipped seeds were scored
(:func:`~experiments.reproduce.evaluate_v2`).

Each run's record (the test numbers, the validation curve, precision, time, command and
commit) goes into ``<out>/results/length/e<E>-seed<S>-<precision>.json`` and every record
so far into ``results/length/length.md``, beside the shipped seeds. Resumable: a record
that exists is not redone, and a checkpoint already trained in ``<work>/length/`` is only
re-evaluated. Needs the catworld v2 splits in ``<work>/catworld/`` (reproduce renders
them) and the shipped ``results/seed-0/constant_map.npy``.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import sys
import time
from pathlib import Path

from catviz.core.atomic import atomic_write_text
from catviz.core.provenance import command_line, git_commit, json_safe

#: The table's columns: header -> key of :func:`evaluate_v2`'s numbers.
COLUMNS = {
    "ΔT legged-only": "dT_legged_only",
    "ΔT shared": "dT_shared",
    "vector only ΔT legged-only": "vector_only_dT_legged_only",
    "Emb-W": "planned_emb_w",
    "Emb-L": "planned_emb_l",
    "GT AUROC wheeled": "gt_auroc_wheeled",
    "GT AUROC legged": "gt_auroc_legged",
    "GT AUROC differential": "gt_auroc_differential",
}


def record_name(epochs: int, seed: int, bf16: bool) -> str:
    """``e24-seed1-fp32``: one run's name, for its record and its work folder."""
    return f"e{epochs}-seed{seed}-{'bf16' if bf16 else 'fp32'}"


def read_curve(path: Path) -> list[dict[str, float]]:
    """The rows of a training run's ``curves.csv`` that were validated (val_loss set),
    numbers as floats."""
    with path.open(newline="") as f:
        rows = list(csv.DictReader(f))
    return [{k: float(v) for k, v in row.items() if v != ""} for row in rows if row.get("val_loss")]


def length_markdown(
    records: list[dict], shipped: dict[str, dict[str, float]], shipped_steps: int
) -> str:
    """The records as a table (one row per run, the shipped seeds first: ``shipped``,
    seed -> numbers, trained for ``shipped_steps`` under bf16), with each run's
    validation curve below it."""
    header = ["run", "steps", "precision", "train (min)", *COLUMNS]
    lines = [
        "**Training length: the shipped recipe at more epochs (catworld v2 test split)**",
        "",
        "| " + " | ".join(header) + " |",
        "|" + "---|" * len(header),
    ]
    for seed, got in sorted(shipped.items()):
        cells = [f"{got[key]:.3f}" for key in COLUMNS.values()]
        lines.append(
            f"| shipped seed {seed} | {shipped_steps} | bf16 | – | " + " | ".join(cells) + " |"
        )
    for r in records:
        cells = [f"{r['means'][key]:.3f}" for key in COLUMNS.values()]
        lines.append(
            f"| {r['name']} | {r['steps']} | {r['precision']} | {r['train_s'] / 60:.0f} | "
            + " | ".join(cells)
            + " |"
        )
    lines += ["", "Validation curves (val split; the last row is the end of training):", ""]
    for r in records:
        lines.append(
            f"- {r['name']}: "
            + "; ".join(
                f"step {row['step']:.0f}: val loss {row['val_loss']:.3f}, GT AUROC wheeled "
                f"{row.get('wheeled/gt_auroc', float('nan')):.3f} / legged "
                f"{row.get('legged/gt_auroc', float('nan')):.3f}, ΔT legged-only "
                f"{row.get('dT/legged_only', float('nan')):.3f} / shared "
                f"{row.get('dT/shared', float('nan')):.3f}"
                for row in r["curve"]
            )
        )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> None:
    from catviz.train.commands import run_training
    from experiments.reproduce import (
        evaluate_v2,
        parse_after_reproduce,
        parser,
        v2_run_config,
    )

    ap = parser()
    ap.description = __doc__.splitlines()[0]
    ap.add_argument("--seed", type=int, default=1, help="the decoder seed (default 1)")
    ap.add_argument("--val-every", type=int, default=3, help="validate every N epochs")
    args, splits = parse_after_reproduce(ap, argv)
    results = args.out / "results"
    prior = results / "seed-0" / "constant_map.npy"
    name = record_name(args.epochs, args.seed, args.bf16)
    path = results / "length" / f"{name}.json"
    if not path.is_file():
        folder = args.work / "length" / name
        ckpt = folder / "ckpt"
        cfg = v2_run_config(
            args,
            splits,
            seed=args.seed,
            out=ckpt,
            init=args.out,
            run_dir=folder / "run",
            pretrain=False,
            cat_overrides={"prototype": args.prototype},
        )
        cfg = dataclasses.replace(
            cfg, train_config=dataclasses.replace(cfg.train_config, val_every=args.val_every)
        )
        t0 = time.perf_counter()
        if not (ckpt / "model.safetensors").is_file():
            run_training(cfg)
        train_s = time.perf_counter() - t0
        means = evaluate_v2(ckpt, splits, folder / "eval", prior)
        curve = read_curve(folder / "run" / "curves.csv")
        record = {
            "name": name,
            "epochs": args.epochs,
            "steps": int(curve[-1]["step"]),
            "seed": args.seed,
            "precision": "bf16" if args.bf16 else "fp32",
            "train_s": round(train_s, 1),
            "means": means,
            "curve": curve,
            "command": command_line(),
            "commit": git_commit(),
        }
        atomic_write_text(path, json.dumps(json_safe(record), indent=2) + "\n")
    records = [json.loads(p.read_text()) for p in sorted((results / "length").glob("*.json"))]
    summary = results / "summary.json"
    shipped = json.loads(summary.read_text())["seeds"] if summary.is_file() else {}
    shipped_steps = int(read_curve(args.out / "curves.csv")[-1]["step"])
    md = length_markdown(records, shipped, shipped_steps)
    atomic_write_text(results / "length" / "length.md", md)
    print(md)


if __name__ == "__main__":
    # run as a file (`python experiments/X.py`): the checkout's root on the path, so the
    # scripts import each other as experiments.* (as the tests do)
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    main()
