"""Checkpoints: bit-exact round trip, refusal of tampered/pickled/mismatched folders,
and the per-frame runner built from a checkpoint."""

from __future__ import annotations

import hashlib
import json
import pickle
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

from catviz.cat.checkpoint import from_pretrained, save_pretrained
from catviz.cat.inference import CATRunner
from catviz.cat.model import CATConfig, CATModel
from catviz.cat.presets import Preset, lite_preset, save_untrained
from catviz.core.errors import CatvizError
from catviz.perception.encoders import EncoderConfig, build_encoder
from catviz.perception.segmenter import SegmenterConfig, build_segmenter
from catviz.profiles import load_profiles
from tests._random_perception import (
    TINY_CLIPSEG_SIZE,
    random_prompt_ids,
    save_random_clipseg,
    save_random_dinov3,
)


def _tiny_lite_preset() -> Preset:
    cat = CATConfig(
        enc_dim=16, fused_dim=16, feat_dim=8, grid=4, decoder_channels=(16, 8, 8, 8), spade_hidden=8
    )
    return Preset(
        cat=cat.with_profiles(load_profiles()),
        encoder=EncoderConfig(kind="lite", lite_dim=16, lite_widths=(8, 8, 16), image_size=64),
        segmenter=SegmenterConfig(kind="lite", image_size=64, lite_widths=(8, 8, 8)),
    )


@pytest.fixture
def lite_ckpt(tmp_path) -> Path:
    return save_untrained(tmp_path / "ckpt", _tiny_lite_preset(), seed=3)


def _frame(h: int = 48, w: int = 64) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(0)
    depth = rng.uniform(0.5, 8.0, (h, w)).astype(np.float32)
    depth[0] = np.nan
    return rng.integers(0, 256, (h, w, 3), dtype=np.uint8), depth


def test_round_trip_is_bit_exact(tmp_path):
    preset = _tiny_lite_preset()
    torch.manual_seed(0)
    model = CATModel(preset.cat)
    with torch.no_grad():  # make the buffers non-trivial too
        model.update_prototype("legged", torch.randn(10, 8))
    enc, seg = build_encoder(preset.encoder), build_segmenter(preset.segmenter)
    folder = save_pretrained(
        tmp_path / "c",
        model,
        preset.encoder,
        preset.segmenter,
        encoder=enc,
        segmenter=seg,
        provenance={"epochs": 0},
    )
    assert sorted(p.name for p in folder.iterdir()) == ["config.json", "model.safetensors"]
    ck = from_pretrained(folder)
    assert ck.model.config == model.config
    assert ck.encoder_config == preset.encoder and ck.segmenter_config == preset.segmenter
    assert ck.provenance == {"epochs": 0}
    for k, v in model.state_dict().items():
        assert torch.equal(ck.model.state_dict()[k], v), k
    for k, v in enc.state_dict().items():
        assert torch.equal(ck.encoder_state[k], v), k
    for k, v in seg.state_dict().items():
        assert torch.equal(ck.segmenter_state[k], v), k
    meta = json.loads((folder / "config.json").read_text())
    assert meta["profiles"]["wheeled"]["paved"] == 1.0
    assert meta["prompts"][0] == "paved ground" and meta["cat"]["conditioning"] == "spade"
    # And saving the loaded checkpoint again gives identical weights.
    again = save_pretrained(
        tmp_path / "d", ck.model, ck.encoder_config, ck.segmenter_config, encoder=enc, segmenter=seg
    )
    a, b = load_file(folder / "model.safetensors"), load_file(again / "model.safetensors")
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def test_tampered_weights_are_refused(lite_ckpt):
    w = lite_ckpt / "model.safetensors"
    data = bytearray(w.read_bytes())
    data[-3] ^= 0xFF
    w.write_bytes(bytes(data))
    with pytest.raises(CatvizError, match="tampered"):
        from_pretrained(lite_ckpt)


def test_edited_profile_vector_is_refused(lite_ckpt):
    cfg = lite_ckpt / "config.json"
    meta = json.loads(cfg.read_text())
    meta["profiles"]["wheeled"]["stairs"] = 1.0
    cfg.write_text(json.dumps(meta))
    with pytest.raises(CatvizError, match="differs"):
        from_pretrained(lite_ckpt)


def test_mismatched_config_is_refused(lite_ckpt):
    cfg = lite_ckpt / "config.json"
    meta = json.loads(cfg.read_text())
    meta["cat"]["decoder_channels"] = [16, 16, 8, 8]  # hash still matches the weights
    cfg.write_text(json.dumps(meta))
    with pytest.raises(CatvizError, match="mismatched checkpoint"):
        from_pretrained(lite_ckpt)


class _Boom:
    """Unpickling this writes a marker file: proof that nothing was unpickled."""

    marker: Path

    def __reduce__(self):
        return (Path.write_text, (self.marker, "unpickled!"))


def test_pickles_are_never_loaded(tmp_path):
    boom = _Boom()
    boom.marker = tmp_path / "MARKER"
    blob = pickle.dumps(boom)
    pt = tmp_path / "model.pt"
    pt.write_bytes(blob)
    with pytest.raises(CatvizError, match="pickle"):
        from_pretrained(pt)
    folder = tmp_path / "hf_style"
    folder.mkdir()
    (folder / "pytorch_model.bin").write_bytes(blob)
    with pytest.raises(CatvizError, match="pickle"):
        from_pretrained(folder)
    # A pickle renamed to model.safetensors, with a matching hash: still refused.
    ck = save_untrained(tmp_path / "renamed", _tiny_lite_preset())
    (ck / "model.safetensors").write_bytes(blob)
    meta = json.loads((ck / "config.json").read_text())
    meta["weights"]["sha256"] = hashlib.sha256(blob).hexdigest()
    (ck / "config.json").write_text(json.dumps(meta))
    with pytest.raises(CatvizError, match="not a readable safetensors"):
        from_pretrained(ck)
    assert not boom.marker.exists()


def test_missing_checkpoint_and_missing_files(tmp_path):
    with pytest.raises(CatvizError, match="not found"):
        from_pretrained(tmp_path / "nope")
    (tmp_path / "empty").mkdir()
    with pytest.raises(CatvizError, match="missing"):
        from_pretrained(tmp_path / "empty")


def test_runner_from_lite_checkpoint(lite_ckpt):
    runner = CATRunner.from_checkpoint(lite_ckpt)
    assert runner.profiles == ("wheeled", "legged", "differential", "atv", "car")
    rgb, depth = _frame()
    maps = runner(rgb, depth, ["wheeled", "legged"])
    assert maps.semantic.shape == (64, 64, 10)
    assert set(maps.traversability) == {"wheeled", "legged"}
    for name in ("wheeled", "legged"):
        t = maps.traversability[name]
        assert t.shape == (64, 64) and t.dtype == np.float32
        assert t.min() >= -1.0 and t.max() <= 1.0
        assert maps.modulated[name].shape == (64, 64, 10)
        np.testing.assert_allclose(maps.suitability[name], maps.modulated[name].sum(-1))
    assert np.abs(maps.traversability["wheeled"] - maps.traversability["legged"]).max() > 1e-4
    assert set(maps.timings_ms) == {"encoder", "segmenter", "decoder", "total"}
    with pytest.raises(CatvizError, match="not in this checkpoint"):
        runner(rgb, depth, ["hovercraft"])
    semantic_only = runner(rgb, depth, [])
    assert semantic_only.traversability == {} and semantic_only.semantic.shape == (64, 64, 10)


def test_runner_dinov3_clipseg_checkpoint_and_override(tmp_path):
    """A checkpoint that references tiny DINOv3/CLIPSeg folders by path (not copied)."""
    dino = save_random_dinov3(tmp_path / "dino", hidden=32)
    clipseg = save_random_clipseg(tmp_path / "clipseg")
    cat = CATConfig(
        enc_dim=32, fused_dim=16, feat_dim=8, grid=14, decoder_channels=(8, 8, 8, 8), spade_hidden=8
    ).with_profiles(load_profiles())
    enc_cfg = EncoderConfig(kind="dinov3", source=str(dino))
    seg_cfg = SegmenterConfig(kind="clipseg", source=str(clipseg), image_size=TINY_CLIPSEG_SIZE)
    folder = save_pretrained(tmp_path / "ck", CATModel(cat), enc_cfg, seg_cfg)
    assert set(load_file(folder / "model.safetensors")) == {
        f"cat.{k}" for k in CATModel(cat).state_dict()
    }  # frozen models not copied
    ids, mask = random_prompt_ids()
    runner = CATRunner.from_checkpoint(folder, clipseg_input_ids=ids, clipseg_attention_mask=mask)
    maps = runner(*_frame(), ["atv"])
    assert maps.traversability["atv"].shape == (224, 224)  # the real 14x14 -> 224 shapes
    assert maps.semantic.shape == (224, 224, 10)
    # --encoder with another width than the checkpoint's d: a clear error.
    other = save_random_dinov3(tmp_path / "dino16", hidden=16)
    with pytest.raises(CatvizError, match="expects d=32"):
        CATRunner.from_checkpoint(
            folder, encoder=str(other), clipseg_input_ids=ids, clipseg_attention_mask=mask
        )


def test_lite_preset_saves_and_loads(tmp_path):
    ck = from_pretrained(save_untrained(tmp_path / "lite", lite_preset()))
    assert ck.provenance["trained"] is False
    assert ck.model.config.decoder_channels == (128, 64, 32, 32)


def test_runner_bf16_gives_float32_maps_in_range(lite_ckpt):
    runner = CATRunner.from_checkpoint(lite_ckpt, dtype="bf16")
    assert runner.model.fuse.weight.dtype == torch.bfloat16
    maps = runner(*_frame(), ["differential"])
    t = maps.traversability["differential"]
    assert t.dtype == np.float32 and t.min() >= -1.0 and t.max() <= 1.0
    np.testing.assert_allclose(maps.semantic.sum(-1), 1.0, atol=1e-5)
    with pytest.raises(CatvizError, match="dtype"):
        CATRunner.from_checkpoint(lite_ckpt, dtype="fp8")
