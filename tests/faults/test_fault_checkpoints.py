"""Fault injection: checkpoint configs that would allocate absurd tensors, and a damaged
feature cache.

Outcomes (docs/faults.md): a dimension outside 1..16384, a non-finite float or a
profile vector value outside [0, 1] in ``config.json`` is one CatvizError naming every
such field, raised before any tensor is allocated; a feature-cache entry that cannot be
read is recomputed with a note, and the run's features equal a clean run's.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
import torch

from catviz.cat.checkpoint import CONFIG_FILE, WEIGHTS_FILE, from_pretrained
from catviz.cat.presets import lite_preset, save_untrained
from catviz.errors import CatvizError
from catviz.hashing import file_sha256
from catviz.profiles import load_profiles
from catviz.train.dataset import load_recording
from tests._flatworld import FlatWorld, write_flat_bag


@pytest.fixture(scope="module")
def ckpt(tmp_path_factory) -> Path:
    return save_untrained(tmp_path_factory.mktemp("c") / "init", lite_preset(), seed=0)


def tampered(ckpt: Path, tmp_path: Path, section: str, key: str, value) -> Path:
    out = tmp_path / f"bad-{key}"
    shutil.copytree(ckpt, out)
    meta = json.loads((out / CONFIG_FILE).read_text())
    meta[section][key] = value
    meta["weights"]["sha256"] = file_sha256(out / WEIGHTS_FILE)
    (out / CONFIG_FILE).write_text(json.dumps(meta))
    return out


@pytest.mark.parametrize(
    ("section", "key", "value", "needle"),
    [
        ("cat", "enc_dim", 10**9, "CATConfig.enc_dim = 1000000000 (must be 1..16384)"),
        ("cat", "feat_dim", -3, "CATConfig.feat_dim = -3"),
        ("cat", "decoder_channels", [64, 0, 32, 32], "CATConfig.decoder_channels = 0"),
        ("cat", "ema_momentum", float("nan"), "CATConfig.ema_momentum = nan (must be finite)"),
        ("encoder", "image_size", 10**7, "EncoderConfig.image_size = 10000000"),
        ("segmenter", "head_widths", [96, 64, 10**6], "SegmenterConfig.head_widths = 1000000"),
    ],
)
def test_absurd_sizes_are_refused_before_any_tensor(ckpt, tmp_path, section, key, value, needle):
    bad = tampered(ckpt, tmp_path, section, key, value)
    with pytest.raises(CatvizError, match=r"config\.json: ") as err:
        from_pretrained(bad)
    assert needle in str(err.value)


def test_a_damaged_feature_cache_entry_is_recomputed_with_a_note(ckpt, tmp_path):
    from catviz.cat.inference import CATRunner

    bag = tmp_path / "run_wheeled.bag"
    write_flat_bag(bag, "ros1", n_frames=4, world=FlatWorld(width=64, height=48, fx=50.0))
    runner = CATRunner.from_checkpoint(ckpt)
    cache = tmp_path / "cache"

    def load(log):
        return load_recording(
            bag,
            profiles=load_profiles(),
            encoder=runner.encoder,
            segmenter=runner.segmenter,
            cache_dir=cache,
            out_size=224,
            log=log,
        )

    first = load(lambda s: None)
    [entry] = list(cache.rglob("*.safetensors"))
    entry.write_bytes(entry.read_bytes()[: entry.stat().st_size // 2])  # a torn write
    notes: list[str] = []
    again = load(notes.append)
    assert any("unreadable" in n and "recomputing" in n for n in notes)
    assert torch.equal(first.f_vis, again.f_vis)
    notes.clear()
    load(notes.append)  # the entry was replaced: read from the cache, no note
    assert any("from the cache" in n for n in notes) and not any("unreadable" in n for n in notes)
