"""Table IV with the shipped model's budget: each ablation variant trained by the shipped
recipe (``experiments.reproduce``), three decoder seeds, mean ± sd::

    python experiments/table4.py --work out/cat-lite-work

Every variant of :data:`catviz.eval.ablation.VARIANTS` except the full model is
trained exactly as ``model/cat-lite``'s seeds 1 and 2 were (:func:`v2_run_config`: the
same catworld v2 train split and cached frozen features, paired labels, perturbed
vectors, demoted negatives, epochs, batch, bf16), from the shipped checkpoint's frozen
encoder and segmenter head with a freshly seeded decoder of the variant's architecture.
Each checkpoint is scored by ``catviz eval`` on the test split. The full model's row is
the shipped seeds' own results (``model/cat-lite/results/seed-N``), so reproduce must
have run first in the same ``--work``.

Resumable: a (variant, seed) whose result file exists in ``<out>/results/table4/`` is
not redone (with every run done, the command only rewrites ``table4.md`` from them); a
checkpoint already trained in ``<work>/table4/`` is only re-evaluated. Seeds go
outermost, so an interrupted run leaves whole seeds of every variant.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

from catviz.core.atomic import atomic_write_bytes
from catviz.core.provenance import command_line, git_commit, json_safe
from catviz.eval.ablation import VARIANTS, Variant

#: Table IV's columns: header -> key of ``catviz eval``'s metrics.json means.
COLUMNS = {
    "Path-vs-Rest AUROC ↑": "t2/cat/auroc",
    "Emb-W ↑": "pp/cat/emb_w",
    "Emb-L ↑": "pp/cat/emb_l",
    "ΔT legged-only ↑": "cap/cat/legged_only",
    "ΔT shared (→ 0)": "cap/cat/shared",
}
FULL = "full"


def result_path(results: Path, variant: str, seed: int) -> Path:
    """Where one (variant, seed)'s numbers are kept: ``results/table4/<variant>-seed-N``."""
    return results / "table4" / f"{variant}-seed-{seed}.json"


def eval_means(ckpt: Path, test: Path, out: Path, prior: Path, every: int) -> dict[str, float]:
    """``catviz eval`` of ``ckpt`` on the test split into ``out``; the :data:`COLUMNS`
    numbers of its pooled means."""
    from experiments.reproduce import eval_test_split

    means = eval_test_split(ckpt, test, out, prior, every)
    return {key: float(means[key]) for key in COLUMNS.values()}


def full_model_means(results: Path, seed: int) -> dict[str, float] | None:
    """The shipped model's seed ``seed`` numbers from reproduce's own eval, if present."""
    path = results / f"seed-{seed}" / "metrics.json"
    if not path.is_file():
        return None
    means = json.loads(path.read_text())["datasets"][0]["means"]
    return {key: float(means[key]) for key in COLUMNS.values()}


def collect(results: Path, seeds: int) -> dict[str, dict[int, dict[str, float]]]:
    """variant -> seed -> numbers, for every (variant, seed) measured so far."""
    got: dict[str, dict[int, dict[str, float]]] = {}
    for v in VARIANTS:
        for seed in range(seeds):
            if v.name == FULL:
                m = full_model_means(results, seed)
            else:
                p = result_path(results, v.name, seed)
                m = json.loads(p.read_text())["means"] if p.is_file() else None
            if m is not None:
                got.setdefault(v.name, {})[seed] = m
    return got


def run_precision(record: dict[str, object]) -> str:
    """ "bf16" or "fp32": how one (variant, seed) was trained. Records written before the
    key existed say it in their command line (``--no-bf16``; the default was bf16 then)."""
    bf16 = record.get("bf16", "--no-bf16" not in str(record.get("command", "")))
    return "bf16" if bf16 else "fp32"


def precision_note(results: Path, seeds: int) -> str:
    """One line saying which runs trained under bf16 autocast and which in fp32 (a CPU
    without bf16 units emulates it, ~9x slower than fp32, so runs there use fp32)."""
    by: dict[str, list[str]] = {}
    for v in VARIANTS:
        for seed in range(seeds):
            p = result_path(results, v.name, seed)
            if v.name != FULL and p.is_file():
                by.setdefault(run_precision(json.loads(p.read_text())), []).append(
                    f"{v.name} {seed}"
                )
    if set(by) <= {"bf16"}:
        return "Every variant run trained under bf16 autocast."
    parts = [f"{prec}: {', '.join(runs)}" for prec, runs in sorted(by.items())]
    return "Precision per (variant, seed) run: " + "; ".join(parts) + "."


def mean_sd(values: list[float]) -> str:
    """``0.712 ± 0.005`` (sample sd); one value alone has no ± part."""
    if len(values) == 1:
        return f"{values[0]:.3f}"
    return f"{statistics.mean(values):.3f} ± {statistics.stdev(values):.3f}"


def table_markdown(
    got: dict[str, dict[int, dict[str, float]]], seeds: int, notes: list[str]
) -> str:
    """Table IV as Markdown: one row per variant, each cell mean ± sd over its seeds."""
    header = ["Variant", "seeds", *COLUMNS]
    lines = [
        "**Table IV: ablation of the capability conditioning (catworld v2 test split, "
        "the shipped budget)**",
        "",
        "| " + " | ".join(header) + " |",
        "|" + "---|" * len(header),
    ]
    for v in VARIANTS:
        per_seed = got.get(v.name, {})
        label = f"{v.group}: {v.label}" if v.group else v.label
        if not per_seed:
            lines.append(f"| {label} | 0/{seeds} |" + " – |" * len(COLUMNS))
            continue
        cells = [mean_sd([per_seed[s][key] for s in sorted(per_seed)]) for key in COLUMNS.values()]
        lines.append(f"| {label} | {len(per_seed)}/{seeds} | " + " | ".join(cells) + " |")
    return "\n".join([*lines, "", *notes, ""])


def run_one(
    args: argparse.Namespace, v: Variant, seed: int, splits: dict[str, Path], results: Path
) -> dict[str, object]:
    """Train (unless already trained) and evaluate one (variant, seed); returns its record."""
    from catviz.train.commands import run_training
    from experiments.reproduce import V2_EVERY, v2_run_config

    folder = args.work / "table4" / v.name
    ckpt = folder / f"seed-{seed}"
    t0 = time.perf_counter()
    if not (ckpt / "model.safetensors").is_file():
        run_training(
            v2_run_config(
                args,
                splits,
                seed=seed,
                out=ckpt,
                init=args.out,
                run_dir=folder / f"run-seed{seed}",
                pretrain=False,
                cat_overrides=v.overrides,
            )
        )
    train_s = time.perf_counter() - t0
    means = eval_means(
        ckpt,
        splits["test"],
        folder / f"eval-seed{seed}",
        results / "seed-0" / "constant_map.npy",
        V2_EVERY,
    )
    return {
        "variant": v.name,
        "label": v.label,
        "overrides": v.overrides,
        "seed": seed,
        "bf16": args.bf16,
        "means": means,
        "train_s": round(train_s, 1),
        "eval_s": round(time.perf_counter() - t0 - train_s, 1),
        "command": command_line(),
        "commit": git_commit(),
    }


def main(argv: list[str] | None = None) -> None:
    from experiments.reproduce import V2_EVERY, parse_after_reproduce, parser

    ap = parser()
    ap.description = __doc__.splitlines()[0]
    ap.add_argument(
        "--variants", default=None, help="comma-separated variant names (default: every one)"
    )
    args, splits = parse_after_reproduce(ap, argv)
    results = args.out / "results"
    wanted = [
        v
        for v in VARIANTS
        if v.name != FULL and (not args.variants or v.name in args.variants.split(","))
    ]
    notes = [
        f"Every variant: the shipped recipe (`experiments.reproduce` defaults: "
        f"{args.epochs} epochs of batch 4 over every {V2_EVERY}th train frame, paired labels, "
        f"perturbation {args.perturb_vectors:g}, demoted negatives "
        f"{args.demoted_negatives:g}), decoder seeds 0..{args.seeds - 1}"
        f", frozen encoder and segmenter head of {args.out.name}. CAT (full): the "
        "shipped seeds (bf16). Emb-W/L on paired planned paths; ΔT = T_legged − T_wheeled on "
        "the (T+1)/2 scale per ground-truth region."
    ]

    def write_table() -> None:
        md = table_markdown(
            collect(results, args.seeds), args.seeds, [*notes, precision_note(results, args.seeds)]
        )
        atomic_write_bytes(results / "table4" / "table4.md", md.encode())
        print(md, flush=True)

    for seed in range(args.seeds):
        for v in wanted:
            path = result_path(results, v.name, seed)
            if path.is_file():
                continue
            print(f"table4: {v.name} seed {seed}", flush=True)
            record = run_one(args, v, seed, splits, results)
            atomic_write_bytes(path, (json.dumps(json_safe(record), indent=2) + "\n").encode())
            write_table()
    write_table()  # also when every run was already done: the table from the records


if __name__ == "__main__":
    # run as a file (`python experiments/X.py`): the checkout's root on the path, so the
    # scripts import each other as experiments.* (as the tests do)
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    main()
