"""CAT checkpoints: a folder with ``config.json`` + ``model.safetensors``. Never unpickled.

``config.json`` holds everything needed to rebuild the model: the CAT dims and variant,
the encoder and segmenter configs (frozen hub models referenced by id or path, not
copied), the prompts and class names, the profiles with their traversability vectors,
training provenance, and the SHA-256 of ``model.safetensors``.

``model.safetensors`` holds the trainable CAT weights and buffers (prefix ``cat.``) and
the weights trained here: the lite encoder (prefix ``encoder.``) and the lite or
feature-head segmenter (prefix ``segmenter.``). Pretrained frozen weights (EfficientNet-
Lite0, DINOv3, CLIPSeg) are never copied: the config references them, and for
EfficientNet-Lite0 records the package, file and sha256 it needs (``encoder_weights``),
which :class:`~catviz.perception.encoders.EfficientNetEncoder` checks when it loads.

Every way a checkpoint can be wrong is a :class:`CatvizError` naming the folder: missing
files, a pickle (.pt/.bin/.pth/.ckpt), a hash that does not match (tampered/corrupt),
unknown format, missing/unexpected/mis-shaped tensors, inconsistent profiles.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file

from catviz.cat.model import CATConfig, CATModel
from catviz.core.atomic import atomic_save_safetensors, atomic_write_text
from catviz.core.errors import CatvizError
from catviz.core.hashing import file_sha256
from catviz.core.paths import check_name, require_regular_file
from catviz.core.values import typed_problems
from catviz.perception.encoders import EncoderConfig
from catviz.perception.segmenter import SegmenterConfig

FORMAT = "catviz-cat-checkpoint"
#: encoder / segmenter kinds whose weights are trained here and stored in the checkpoint
STORED_ENCODERS = ("lite",)
STORED_SEGMENTERS = ("lite", "head")
FORMAT_VERSION = 1
CONFIG_FILE = "config.json"
WEIGHTS_FILE = "model.safetensors"
PICKLE_SUFFIXES = (".pt", ".pth", ".bin", ".ckpt", ".pkl", ".pickle")


@dataclass
class Checkpoint:
    """A loaded checkpoint. The frozen encoder/segmenter are built from the configs later
    (see :mod:`catviz.cat.inference`); lite weights are handed over as state dicts."""

    path: Path
    model: CATModel
    encoder_config: EncoderConfig
    segmenter_config: SegmenterConfig
    class_names: tuple[str, ...]
    encoder_state: dict[str, torch.Tensor] | None = None
    segmenter_state: dict[str, torch.Tensor] | None = None
    provenance: dict[str, Any] = field(default_factory=dict)


def save_pretrained(
    path: str | Path,
    model: CATModel,
    encoder_config: EncoderConfig,
    segmenter_config: SegmenterConfig,
    *,
    class_names: tuple[str, ...] | None = None,
    encoder: torch.nn.Module | None = None,
    segmenter: torch.nn.Module | None = None,
    provenance: dict[str, Any] | None = None,
) -> Path:
    """Write ``path/config.json`` and ``path/model.safetensors``; returns the folder.

    ``encoder``/``segmenter``: pass the lite modules so their weights are stored; the
    DINOv3/CLIPSeg ones are referenced by ``config.source`` only. ``provenance``: free
    JSON (training data, commit, epochs...).
    """
    from catviz.core.terrain import TERRAIN_NAMES

    out = Path(path)
    out.mkdir(parents=True, exist_ok=True)
    cfg = model.config
    names = tuple(class_names) if class_names is not None else TERRAIN_NAMES[: cfg.num_classes]
    if len(names) != cfg.num_classes or len(segmenter_config.prompts) != cfg.num_classes:
        raise CatvizError(
            f"{out}: {len(names)} class names and "
            f"{len(segmenter_config.prompts)} prompts for C={cfg.num_classes}"
        )
    tensors: dict[str, torch.Tensor] = {f"cat.{k}": v for k, v in model.state_dict().items()}
    if encoder_config.kind in STORED_ENCODERS:
        if encoder is None:
            raise CatvizError("save_pretrained: a lite encoder's weights must be passed")
        tensors.update({f"encoder.{k}": v for k, v in encoder.state_dict().items()})
    encoder_weights = None
    if encoder_config.kind == "efficientnet":
        from catviz.perception import efficientnet

        encoder_weights = efficientnet.weights_record()
        if encoder_config.weights_sha256 not in (None, encoder_weights["sha256"]):
            raise CatvizError(
                "save_pretrained: the encoder config names other EfficientNet "
                "weights than the installed ones"
            )
        encoder_config = replace(encoder_config, weights_sha256=encoder_weights["sha256"])
    if segmenter_config.kind in STORED_SEGMENTERS:
        if segmenter is None:
            raise CatvizError(
                f"save_pretrained: the {segmenter_config.kind} segmenter's weights must be passed"
            )
        tensors.update({f"segmenter.{k}": v for k, v in segmenter.state_dict().items()})
    # contiguous CPU copies: safetensors refuses views and shared storage.
    tensors = {k: v.detach().cpu().contiguous().clone() for k, v in tensors.items()}
    weights = out / WEIGHTS_FILE
    # Each file atomically: a run stopped half-way (disk full) leaves the old pair or a
    # pair whose hash no longer matches, which from_pretrained refuses.
    atomic_save_safetensors(weights, tensors, metadata={"format": "pt", "catviz": FORMAT})
    config = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "cat": cfg.to_dict(),
        "encoder": asdict(encoder_config),
        **({"encoder_weights": encoder_weights} if encoder_weights else {}),
        "segmenter": asdict(segmenter_config),
        "class_names": list(names),
        "prompts": list(segmenter_config.prompts),
        "profiles": {
            n: dict(zip(names, v, strict=True))
            for n, v in zip(cfg.profile_names, cfg.profile_vectors, strict=True)
        },
        "provenance": provenance or {},
        "weights": {"file": WEIGHTS_FILE, "sha256": file_sha256(weights)},
    }
    atomic_write_text(out / CONFIG_FILE, json.dumps(config, indent=2) + "\n")
    return out


MAX_DIM = 16_384  # the largest width, size or count a checkpoint config may ask for


def size_problems(config: object) -> list[str]:
    """Every int (and int in a tuple) of a config dataclass outside [1, MAX_DIM], every
    float not finite, every float that must be a probability (profile vectors, EMA) outside
    [0, 1]: what would otherwise allocate terabytes or NaN before any check."""
    problems = []
    name = type(config).__name__
    for f in dataclasses.fields(config):  # type: ignore[arg-type]
        value = getattr(config, f.name)
        values = value if isinstance(value, tuple) else (value,)
        flat = [v for x in values for v in (x if isinstance(x, tuple) else (x,))]
        for v in flat:
            if isinstance(v, bool) or not isinstance(v, int | float):
                continue
            if isinstance(v, int) and not 1 <= v <= MAX_DIM:
                problems.append(f"{name}.{f.name} = {v} (must be 1..{MAX_DIM})")
                break
            if isinstance(v, float) and not math.isfinite(v):
                problems.append(f"{name}.{f.name} = {v} (must be finite)")
                break
            if f.name in ("profile_vectors", "ema_momentum") and not 0.0 <= v <= 1.0:
                problems.append(f"{name}.{f.name} has {v} (must be in [0, 1])")
                break
    return problems


def parse_config(
    meta: dict[str, Any], cfg_path: Path
) -> tuple[CATConfig, EncoderConfig, SegmenterConfig, tuple[str, ...]]:
    """The model configs and class names of a checkpoint's parsed ``config.json``: every
    field of its type, every size in range, the profiles consistent; else one line
    naming the file (nothing is allocated from these numbers before this returns)."""
    cat_cfg = _section(meta, "cat", CATConfig, cfg_path)
    enc_cfg = _section(meta, "encoder", EncoderConfig, cfg_path)
    seg_cfg = _section(meta, "segmenter", SegmenterConfig, cfg_path)
    class_names = meta.get("class_names")
    if not isinstance(class_names, list) or not all(isinstance(c, str) for c in class_names):
        raise CatvizError(f"{cfg_path}: class_names must be a list of strings")
    class_names = tuple(class_names)
    profiles = meta.get("profiles")
    if not isinstance(profiles, dict) or not all(isinstance(v, dict) for v in profiles.values()):
        raise CatvizError(f"{cfg_path}: profiles must be an object of objects (one per profile)")
    for name in cat_cfg.profile_names:  # they name map keys, files and Rerun entities
        check_name(name, f"{cfg_path}: cat.profile_names:")
    problems = [p for c in (cat_cfg, enc_cfg, seg_cfg) for p in size_problems(c)]
    if problems:  # before CATModel or an encoder allocates anything from these numbers
        raise CatvizError(f"{cfg_path}: {'; '.join(problems)}")
    if len(class_names) != cat_cfg.num_classes or len(seg_cfg.prompts) != cat_cfg.num_classes:
        raise CatvizError(
            f"{cfg_path}: {len(class_names)} classes and {len(seg_cfg.prompts)} "
            f"prompts for C={cat_cfg.num_classes}"
        )
    for name, vec in zip(cat_cfg.profile_names, cat_cfg.profile_vectors, strict=True):
        listed = profiles.get(name, {})
        if [listed.get(c) for c in class_names] != list(vec):
            raise CatvizError(
                f"{cfg_path}: profile {name!r} differs between 'profiles' and 'cat.profile_vectors'"
            )
    return cat_cfg, enc_cfg, seg_cfg, class_names


def _section(meta: dict, key: str, cls: type, cfg_path: Path) -> Any:
    """``cls`` built from ``meta[key]``, every field of the declared type, or one line
    naming each that is not (before any number reaches a tensor)."""
    raw = meta.get(key)
    if not isinstance(raw, dict):
        raise CatvizError(f"{cfg_path}: {key!r} must be an object, got {raw!r:.40}")
    problems = typed_problems(cls, raw, key)
    if problems:
        raise CatvizError(f"{cfg_path}: {len(problems)} invalid field(s): {'; '.join(problems)}")
    try:
        return cls(**raw)
    except (TypeError, ValueError, CatvizError) as exc:  # the dataclass's own checks
        raise CatvizError(f"{cfg_path}: {key}: {exc}") from None


def _refuse_pickles(p: Path) -> None:
    if p.is_file() and p.suffix.lower() in PICKLE_SUFFIXES:
        raise CatvizError(
            f"{p}: pickle checkpoints are never loaded (they can run code); "
            "convert it to a folder with config.json + model.safetensors"
        )


def checkpoint_profiles(path: str | Path) -> tuple[str, ...]:
    """The profile names a checkpoint folder scores, from its config.json alone (the
    weights are checked when it loads)."""
    cfg_path = Path(path) / CONFIG_FILE
    require_regular_file(cfg_path, "checkpoint config")
    try:
        names = json.loads(cfg_path.read_text())["cat"]["profile_names"]
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, KeyError, TypeError) as exc:
        raise CatvizError(f"{cfg_path}: no readable cat.profile_names ({exc})") from None
    if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
        raise CatvizError(f"{cfg_path}: cat.profile_names must be a list of names")
    return tuple(names)


def from_pretrained(path: str | Path, map_location: str | torch.device = "cpu") -> Checkpoint:
    """Load a checkpoint folder written by :func:`save_pretrained`, verifying everything."""
    p = Path(path)
    _refuse_pickles(p)
    if not p.exists():
        raise CatvizError(f"checkpoint not found: {p} (pass --checkpoint FOLDER)")
    if not p.is_dir():
        raise CatvizError(f"{p}: a checkpoint is a folder with {CONFIG_FILE} and {WEIGHTS_FILE}")
    cfg_path, weights = p / CONFIG_FILE, p / WEIGHTS_FILE
    if not weights.exists():
        pickles = sorted(q.name for q in p.iterdir() if q.suffix.lower() in PICKLE_SUFFIXES)
        if pickles:
            raise CatvizError(
                f"{p}: holds only pickle weights {pickles}; they are never "
                f"loaded (they can run code). Save {WEIGHTS_FILE} instead"
            )
        raise CatvizError(f"{p}: {WEIGHTS_FILE} is missing")
    if not cfg_path.exists():
        raise CatvizError(f"{p}: {CONFIG_FILE} is missing")
    require_regular_file(cfg_path, "checkpoint config")
    require_regular_file(weights, "checkpoint weights")
    try:
        meta = json.loads(cfg_path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise CatvizError(f"{cfg_path}: not valid JSON ({exc})") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise CatvizError(f"{cfg_path}: not a catviz CAT checkpoint (format != {FORMAT!r})")
    if meta.get("format_version") != FORMAT_VERSION:
        raise CatvizError(
            f"{cfg_path}: format_version {meta.get('format_version')} is not "
            f"supported (this catviz reads {FORMAT_VERSION})"
        )
    weights_meta = meta.get("weights")
    expected = weights_meta.get("sha256") if isinstance(weights_meta, dict) else None
    actual = file_sha256(weights)
    if expected != actual:
        raise CatvizError(
            f"{weights}: SHA-256 {actual[:12]}... does not match config.json "
            f"({str(expected)[:12]}...): tampered or corrupt checkpoint"
        )
    cat_cfg, enc_cfg, seg_cfg, class_names = parse_config(meta, cfg_path)
    try:
        tensors = load_file(str(weights), device=str(map_location))
    except (SafetensorError, OSError) as exc:
        raise CatvizError(f"{weights}: not a readable safetensors file ({exc})") from None
    # A hash says the file is the one that was saved, not that training went well: NaN
    # weights (a diverged run) would give NaN maps on every frame.
    broken = [k for k, t in tensors.items() if t.is_floating_point() and not t.isfinite().all()]
    if broken:
        raise CatvizError(
            f"{weights}: {len(broken)} tensor(s) hold NaN or infinite values "
            f"({', '.join(broken[:3])}); the training that wrote them diverged: train "
            "again (a lower --lr)"
        )

    def part(prefix: str) -> dict[str, torch.Tensor]:
        return {k[len(prefix) :]: v for k, v in tensors.items() if k.startswith(prefix)}

    # Built with its random start (~0.02 s), not on the "meta" device as EfficientNet is:
    # the prototypes' seeded CPU generator makes torch import ~800 modules there (sympy,
    # dynamo: 1.5 s of CPU before a replay's first frame).
    model = CATModel(cat_cfg)
    _load_strict(model, part("cat."), weights, "CAT model")
    if not torch.equal(
        model.traversability.cpu(),
        torch.tensor(cat_cfg.profile_vectors, dtype=torch.float32).reshape_as(model.traversability),
    ):
        raise CatvizError(f"{weights}: stored traversability vectors differ from config.json")
    model.to(map_location)
    unknown = [k for k in tensors if not k.startswith(("cat.", "encoder.", "segmenter."))]
    if unknown:
        raise CatvizError(f"{weights}: unexpected tensors {unknown[:5]}")
    enc_state = part("encoder.") or None
    seg_state = part("segmenter.") or None
    if (enc_cfg.kind in STORED_ENCODERS) != (enc_state is not None):
        raise CatvizError(
            f"{weights}: encoder weights present/absent does not match "
            f"encoder kind {enc_cfg.kind!r}"
        )
    if (seg_cfg.kind in STORED_SEGMENTERS) != (seg_state is not None):
        raise CatvizError(
            f"{weights}: segmenter weights present/absent does not match "
            f"segmenter kind {seg_cfg.kind!r}"
        )
    return Checkpoint(
        path=p,
        model=model,
        encoder_config=enc_cfg,
        segmenter_config=seg_cfg,
        class_names=class_names,
        encoder_state=enc_state,
        segmenter_state=seg_state,
        provenance=dict(meta.get("provenance", {})),
    )


def _load_strict(
    module: torch.nn.Module, state: dict[str, torch.Tensor], where: Path, what: str
) -> None:
    """``load_state_dict(strict=True)`` with a one-line CatvizError instead of a traceback."""
    own = module.state_dict()
    missing = sorted(set(own) - set(state))
    unexpected = sorted(set(state) - set(own))
    shapes = [k for k in set(own) & set(state) if own[k].shape != state[k].shape]
    if missing or unexpected or shapes:
        raise CatvizError(
            f"{where}: {what} weights do not fit its config (missing {missing[:3]}, "
            f"unexpected {unexpected[:3]}, wrong shape {shapes[:3]}); mismatched checkpoint"
        )
    module.load_state_dict(state, strict=True)


def load_lite_weights(
    module: torch.nn.Module, state: dict[str, torch.Tensor] | None, where: Path, what: str
) -> None:
    """Load a lite encoder/segmenter state dict from a checkpoint, strictly."""
    if state is None:
        raise CatvizError(f"{where}: no {what} weights in the checkpoint")
    _load_strict(module, state, where, what)
