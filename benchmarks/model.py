"""Per-stage cost of the CAT model on this machine: ms, GFLOPs, frames/s.

    python benchmarks/model.py                       # both setups, fp32 + bf16, 1/2/4 profiles
    python benchmarks/model.py --setups lite --iters 10 --json out.json
    python benchmarks/model.py --no-rerun            # skip the Rerun-logging stage

Setups (random weights: the same compute as trained ones; nothing is downloaded):
  effnet the real EfficientNet-Lite0 ImageNet encoder + the feature-head segmenter (random)
        + the narrower lite decoder: what model/cat-lite is now
  lite  the earlier lite CNN encoder + lite segmenter + the same decoder
  vits  DINOv3 ViT-S/16 (224 px, d = 384) + CLIPSeg rd64-refined (352 px), Table I decoder
        (d' = 384, D = 64), both built from configs, saved and loaded via from_pretrained

Stages: encoder (RGB + depth, one batch of 2), segmenter (one image pass for all 10
prompts), decoder (all requested profiles in one batch), rerun_log (what replay logs of
the model per frame: the maps at the model's resolution, colourised, JPEG-encoded and
written to an .rrd with a static scale onto the image; or any ``module:function`` given
with --log-hook, called as ``fn(maps, profiles)``), and end-to-end frames/s. GFLOPs are counted with
``torch.utils.flop_counter`` (matmuls, convs, attention; resizes and elementwise ops
are not counted). The check that encoders and segmenter run once per frame: the extra
time of 4 profiles over 1, T(4) - T(1), against 3 x the one-profile decoder time.
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

os.environ.setdefault("HF_HUB_OFFLINE", "1")

import catviz  # noqa: F401  first: OpenMP's wait policy, before torch loads it

# isort: split
import numpy as np
import torch
from torch.utils.flop_counter import FlopCounterMode

from catviz.cat.inference import DTYPES, CATRunner, FrameMaps
from catviz.cat.model import CATModel, count_trainable_parameters
from catviz.cat.presets import Preset, lite_preset, offline_preset, paper_preset
from catviz.perception.encoders import build_encoder
from catviz.perception.segmenter import HeadSegmenter, build_segmenter

# The test helpers (synthetic bags, random-weight models) live in tests/: the repo root
# goes on the path when this runs as a script.
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from tests._random_perception import (
    random_prompt_ids,
    save_random_clipseg,
    save_random_dinov3,
)

PAPER_DECODER_MS = 18.8  # projection + SPADE decoder, Jetson Orin Nano (paper, Sec. IV-F)
PAPER_BACKBONE_MS = {"dinov3 rgb+depth": 96.9, "clipseg": 53.4}
PROFILES = ("wheeled", "legged", "differential", "atv")
TARGET_FPS = {("vits", "bf16", 2): 1.5, ("lite", None, 2): 8.0, ("effnet", None, 2): 8.0}

LogHook = Callable[[FrameMaps, list[str]], None]


def build_runner(setup: str, dtype: str, workdir: Path) -> CATRunner:
    """A runner with random weights for ``setup`` in ``dtype`` ("fp32" or "bf16")."""
    torch.manual_seed(0)
    td = DTYPES[dtype]
    ids = mask = None
    if setup == "effnet":
        preset: Preset = offline_preset()
    elif setup == "lite":
        preset = lite_preset()
    elif setup == "vits":
        dino = workdir / "dinov3-vits16"
        clip = workdir / "clipseg-rd64-refined"
        if not dino.exists():
            save_random_dinov3(dino, "vits16")
            save_random_clipseg(clip, "rd64-refined")
        preset = paper_preset(encoder_source=str(dino), segmenter_source=str(clip), enc_dim=384)
        ids, mask = random_prompt_ids(10, length=6, vocab=49408)
    else:
        raise SystemExit(f"unknown setup {setup!r}; use effnet, lite or vits")
    enc = build_encoder(preset.encoder, dtype=td)
    seg = build_segmenter(preset.segmenter, dtype=td, input_ids=ids, attention_mask=mask)
    model = CATModel(preset.cat).eval().to(td)
    return CATRunner(model, enc, seg)


def count_gflops(runner: CATRunner, rgb: np.ndarray, depth: np.ndarray) -> dict[str, float]:
    """GFLOPs per stage for one frame; the decoder figure is per profile."""
    out: dict[str, float] = {}
    seg = runner.segmenter
    with torch.inference_mode():
        if isinstance(seg, HeadSegmenter):  # the head reads the encoder's maps
            taps = runner.encoder.encode_taps(rgb, depth)  # type: ignore[union-attr]
            encode = lambda: runner.encoder.encode_taps(rgb, depth)  # noqa: E731
            segment = lambda: seg.segment_taps(taps)  # noqa: E731
        else:
            encode = lambda: runner.encoder.encode(rgb, depth)  # noqa: E731
            segment = lambda: seg.segment(rgb)  # noqa: E731
        for stage, fn in (
            ("encoder", encode),
            ("segmenter", segment),
            ("decoder", lambda: runner(rgb, depth, ["wheeled"])),
        ):
            counter = FlopCounterMode(display=False)
            with counter:
                fn()
            out[stage] = counter.get_total_flops() / 1e9
    out["decoder"] -= out["encoder"] + out["segmenter"]  # runner() ran all three
    return out


def count_passes(
    runner: CATRunner, rgb: np.ndarray, depth: np.ndarray, n_profiles: int
) -> dict[str, float]:
    """Forward calls of the encoder network and the segmenter's image path in one frame."""
    calls = {"encoder": 0, "segmenter": 0}

    def bump(key: str):
        def hook(*_):
            calls[key] += 1

        return hook

    enc_net = getattr(runner.encoder, "backbone", None) or runner.encoder.net
    if hasattr(enc_net, "_conv_stem"):  # EfficientNet runs through features(), not forward
        enc_net = enc_net._conv_stem
    seg = runner.segmenter
    seg_net = (
        seg.model.clip.vision_model.embeddings
        if hasattr(seg, "model")
        else getattr(seg, "net", None) or seg.grid
    )
    handles = [
        enc_net.register_forward_hook(bump("encoder")),
        seg_net.register_forward_hook(bump("segmenter")),
    ]
    try:
        runner(rgb, depth, list(PROFILES[:n_profiles]))
    finally:
        for h in handles:
            h.remove()
    return {k: float(v) for k, v in calls.items()}


def time_settings(
    runner: CATRunner,
    rgb: np.ndarray,
    depth: np.ndarray,
    counts: list[int],
    iters: int,
    warmup: int,
    log_hook: LogHook | None,
    stat: str = "median",
) -> dict[int, dict[str, float]]:
    """ms per stage (median, or min with --stat min) for each profile count.

    The profile counts are interleaved frame by frame so that load from other processes
    on this shared CPU hits all of them alike (the T(4) - T(1) check compares them).
    Each count has its own warm-up: oneDNN builds new kernels for each new batch size.
    """
    rows: dict[int, list[dict[str, float]]] = {r: [] for r in counts}
    for i in range(warmup + iters):
        for r in counts:
            profiles = list(PROFILES[:r])
            t0 = time.perf_counter()
            maps = runner(rgb, depth, profiles)
            t1 = time.perf_counter()
            timings = dict(maps.timings_ms)
            if log_hook is not None:
                log_hook(maps, profiles)
                timings["rerun_log"] = (time.perf_counter() - t1) * 1e3
            timings["frame"] = (time.perf_counter() - t0) * 1e3
            if i >= warmup:
                rows[r].append(timings)
    # "min" estimates the unloaded cost when other processes share the CPU.
    agg = statistics.median if stat == "median" else min
    return {r: {k: agg(t[k] for t in rs) for k in rs[0]} for r, rs in rows.items()}


def replay_log_hook(rgb: np.ndarray, out_dir: Path) -> LogHook:
    """Log the model's maps the way ``catviz replay`` does, into an .rrd in ``out_dir``."""
    import rerun as rr

    from catviz.pipeline import FrameResult, model_maps
    from catviz.viz.log import jpeg_image, log_model, log_model_static

    rec = rr.RecordingStream("catviz-bench")
    rec.save(out_dir / "bench.rrd")
    image = jpeg_image(rgb)
    h, w = rgb.shape[:2]
    frame_no = iter(range(10**9))
    static_done: list[bool] = []

    def hook(maps: FrameMaps, profiles: list[str]) -> None:
        if not static_done:  # as replay does: styles and map scales once
            log_model_static(rec, (), profiles, (w, h), maps.semantic.shape[0])
            static_done.append(True)
        rec.set_time("frame", sequence=next(frame_no))
        result = FrameResult(frame=None, trajectory=None, maps=model_maps(maps))  # type: ignore[arg-type]
        log_model(rec, result, image)

    return hook


def _load_hook(spec: str | None) -> LogHook | None:
    if not spec:
        return None
    module, _, name = spec.partition(":")
    return getattr(importlib.import_module(module), name)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--setups", default="effnet,lite,vits")
    ap.add_argument("--dtypes", default="fp32,bf16")
    ap.add_argument("--profiles", default="1,2,4")
    ap.add_argument("--iters", type=int, default=7)
    ap.add_argument("--warmup", type=int, default=3)
    ap.add_argument(
        "--stat",
        choices=("median", "min"),
        default="median",
        help="per-stage statistic over the timed frames (min: on a busy CPU)",
    )
    ap.add_argument("--size", default="480x640", help="camera image HxW")
    ap.add_argument("--log-hook", default=None, help="module:function timed as rerun_log")
    ap.add_argument("--no-rerun", action="store_true", help="do not time Rerun logging")
    ap.add_argument("--json", type=Path, default=None, help="also write results here")
    args = ap.parse_args(argv)

    h, w = (int(v) for v in args.size.split("x"))
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
    depth = rng.uniform(0.3, 12.0, (h, w)).astype(np.float32)
    depth[rng.random((h, w)) < 0.05] = np.nan
    hook = _load_hook(args.log_hook)
    log_dir = tempfile.TemporaryDirectory()
    if hook is None and not args.no_rerun:
        hook = replay_log_hook(rgb, Path(log_dir.name))
    counts = [int(v) for v in args.profiles.split(",")]
    print(
        f"torch {torch.__version__}, {torch.get_num_threads()} threads, frame {h}x{w}, "
        f"{args.stat} of {args.iters} after {args.warmup} warm-up; random weights"
    )
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        for setup in args.setups.split(","):
            for dtype in args.dtypes.split(","):
                runner = build_runner(setup, dtype, Path(tmp))
                gflops = count_gflops(runner, rgb, depth) if dtype == "fp32" else None
                params = count_trainable_parameters(runner.model.requires_grad_(True))
                runner.model.requires_grad_(False)
                timed = time_settings(
                    runner, rgb, depth, counts, args.iters, args.warmup, hook, args.stat
                )
                for r, t in timed.items():
                    results.append(
                        {
                            "setup": setup,
                            "dtype": dtype,
                            "profiles": r,
                            "passes": count_passes(runner, rgb, depth, r),
                            "ms": t,
                            "fps": 1e3 / t["frame"],
                            "gflops": gflops,
                            "trainable_params": params,
                        }
                    )
                    print(f"  {setup:4s} {dtype} R={r}: {t['frame']:.0f} ms", file=sys.stderr)
                del runner
    _print_table(results, counts)
    if args.json:
        args.json.write_text(json.dumps(results, indent=2))
    return 0


def _print_table(results: list[dict], counts: list[int]) -> None:
    print()
    print(
        f"{'setup':5s} {'dtype':5s} {'R':>2s} | {'encoder':>8s} {'segment':>8s} "
        f"{'decoder':>8s} {'dec/R':>7s} {'rerun':>6s} | {'frame':>7s} {'fps':>6s} | target"
    )
    for res in results:
        t = res["ms"]
        target = TARGET_FPS.get((res["setup"], res["dtype"], res["profiles"])) or TARGET_FPS.get(
            (res["setup"], None, res["profiles"])
        )
        tgt = f">= {target:g} {'ok' if res['fps'] >= target else 'MISSED'}" if target else ""
        rerun = f"{t['rerun_log']:6.1f}" if "rerun_log" in t else "   n/a"
        print(
            f"{res['setup']:5s} {res['dtype']:5s} {res['profiles']:2d} | "
            f"{t['encoder']:8.1f} {t['segmenter']:8.1f} {t['decoder']:8.1f} "
            f"{t['decoder'] / res['profiles']:7.1f} {rerun} | {t['frame']:7.1f} "
            f"{res['fps']:6.2f} | {tgt}"
        )
    print(
        "(ms; dec/R = decoder ms per profile; rerun = logging the maps as replay does;"
        " n/a with --no-rerun)"
    )
    print()
    seen = set()
    for res in results:
        key = res["setup"]
        if res["gflops"] and key not in seen:
            seen.add(key)
            g = res["gflops"]
            print(
                f"GFLOPs per frame, {key}: encoder {g['encoder']:.2f} (RGB + depth), "
                f"segmenter {g['segmenter']:.2f}, decoder {g['decoder']:.2f} per profile; "
                f"trainable parameters {res['trainable_params'] / 1e6:.2f} M"
            )
    print()
    if 1 in counts and 4 in counts:
        print("Encoders + segmenter once per frame: T(4) - T(1) vs 3 x decoder(1 profile),")
        print("and vs the decoder's own growth dec(4) - dec(1) (the extra frame time is all")
        print("decoder time when nothing else runs per profile)")
        for setup in dict.fromkeys(r["setup"] for r in results):
            for dtype in dict.fromkeys(r["dtype"] for r in results):
                sel = {
                    r["profiles"]: r for r in results if r["setup"] == setup and r["dtype"] == dtype
                }
                if 1 not in sel or 4 not in sel:
                    continue
                t1, t4 = sel[1]["ms"], sel[4]["ms"]
                extra = t4["frame"] - t1["frame"]
                three = 3 * t1["decoder"]
                growth = t4["decoder"] - t1["decoder"]
                ratio = extra / three
                verdict = "within 15%" if abs(ratio - 1) <= 0.15 else "outside 15%"
                print(
                    f"  {setup:4s} {dtype}: T(4)-T(1) = {extra:6.1f} ms; 3 x dec(1) = "
                    f"{three:6.1f} ms (ratio {ratio:.2f}, {verdict}); dec(4)-dec(1) = "
                    f"{growth:6.1f} ms (ratio {extra / growth:.2f}); backbone passes per "
                    f"frame at R=4: encoder {sel[4]['passes']['encoder']:g}, segmenter "
                    f"{sel[4]['passes']['segmenter']:g}"
                )
    print()
    print(
        f"Paper (Jetson Orin Nano): projection + decoder {PAPER_DECODER_MS} ms, DINOv3 "
        f"RGB+depth {PAPER_BACKBONE_MS['dinov3 rgb+depth']} ms, CLIPSeg "
        f"{PAPER_BACKBONE_MS['clipseg']} ms (one profile, ViT-B/16 d = 768)."
    )
    for res in results:
        if res["setup"] == "vits" and res["profiles"] == 1:
            print(
                f"  here, vits {res['dtype']}: decoder {res['ms']['decoder']:.1f} ms = "
                f"{res['ms']['decoder'] / PAPER_DECODER_MS:.1f} x the paper's"
            )


if __name__ == "__main__":
    raise SystemExit(main())
