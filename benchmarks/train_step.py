"""Time of one CAT decoder training step on this machine, per way of computing it.

    python benchmarks/train_step.py                 # batch 4 x 4 profiles, 7 timed steps
    python benchmarks/train_step.py --iters 11 --threads 2

The model is ``offline_preset()``'s decoder (what ``model/cat-lite`` trains), random
weights and inputs; the pixel samples are the Table I counts (256/1024 trajectory and
512/1024 mask positives/negatives per profile per batch). Each variant runs the same
forward, loss, backward and AdamW step:

- ``dense fp32``: the full (B, R, D, 224, 224) unit feature map, then the samples
  gathered from it (what training did before);
- ``sparse fp32``: only the sampled pixels interpolated from the 112 x 112 head output
  (:class:`catviz.cat.model.HeadFeatures`), one gather;
- ``sparse bf16``: the same with the decoder's forward under bfloat16 autocast
  (``catviz train --bf16``); fast only on CPUs with bf16 units (AMX) and on GPUs.

Prints the median and min seconds per step and the speed-up against ``dense fp32``,
measured in one run (the machine is shared and noisy: compare ratios).
"""

from __future__ import annotations

import argparse
import statistics
import time

import catviz  # noqa: F401  first: OpenMP's wait policy, before torch loads it

# isort: split
import torch

from catviz.cat.model import CATModel
from catviz.cat.presets import offline_preset
from catviz.profiles import load_profiles
from catviz.train.loop import use_dist_batchnorm
from catviz.train.losses import TERMS, LossConfig, Samples, cat_loss


def random_samples(
    b: int, r: int, size: int, cfg: LossConfig, gen: torch.Generator
) -> dict[tuple[int, str], Samples]:
    """Table I sample counts per (profile, term), spread over ``b`` frames."""
    out = {}
    for p in range(r):
        for term in TERMS:
            n_pos, n_neg = cfg.counts(term)
            out[(p, term)] = Samples(
                torch.randint(b, (n_pos,), generator=gen),
                torch.randint(size * size, (n_pos,), generator=gen),
                torch.randint(b, (n_neg,), generator=gen),
                torch.randint(size * size, (n_neg,), generator=gen),
            )
    return out


def time_variant(sparse: bool, bf16: bool, iters: int, batch: int) -> list[float]:
    """Seconds per step of ``iters`` steps after one warm-up step."""
    torch.manual_seed(0)
    cfg = offline_preset().cat.with_profiles(load_profiles())
    model = use_dist_batchnorm(CATModel(cfg)).train()
    opt = torch.optim.AdamW(model.parameters(), lr=3e-4)
    gen = torch.Generator().manual_seed(0)
    f_vis = torch.randn(batch, cfg.grid, cfg.grid, 2 * cfg.enc_dim, generator=gen)
    sem = torch.softmax(
        torch.randn(batch, cfg.out_size, cfg.out_size, cfg.num_classes, generator=gen), dim=-1
    )
    idx = torch.arange(len(cfg.profile_names))
    loss_cfg = LossConfig()
    samples = random_samples(batch, len(idx), cfg.out_size, loss_cfg, gen)
    prototypes = model.prototypes
    times = []
    for i in range(iters + 1):
        t0 = time.perf_counter()
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
            out = model(f_vis, sem, idx, sparse=sparse)
        res = cat_loss(out.features, prototypes, samples, loss_cfg, cfg.profile_names)
        opt.zero_grad(set_to_none=True)
        res.loss.backward()
        opt.step()
        if i:
            times.append(time.perf_counter() - t0)
    return times


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--iters", type=int, default=7)
    ap.add_argument("--batch", type=int, default=4)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    variants = {
        "dense fp32": (False, False),
        "sparse fp32": (True, False),
        "sparse bf16": (True, True),
    }
    results = {
        name: time_variant(s, b, args.iters, args.batch) for name, (s, b) in variants.items()
    }
    base = statistics.median(results["dense fp32"])
    print(
        f"decoder training step, batch {args.batch} frames x 4 profiles, {args.iters} "
        f"timed steps, {args.threads} threads"
    )
    print(f"{'variant':14s} {'median s':>9s} {'min s':>7s} {'speed-up':>9s}")
    for name, ts in results.items():
        med = statistics.median(ts)
        print(f"{name:14s} {med:9.3f} {min(ts):7.3f} {base / med:8.2f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
