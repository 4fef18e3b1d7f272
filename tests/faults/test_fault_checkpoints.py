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
from catviz.core.errors import CatvizError
from catviz.core.hashing import file_sha256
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
        ("cat", "ema_momentum", float("nan"), "cat.ema_momentum: nan is not finite"),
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


class _Trap:
    """A pickle that would leave a file behind if anything unpickled it."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (Path.write_text, (self.marker, "code ran"))


def test_a_hub_model_folder_holding_only_a_pickle_is_refused_and_never_unpickled(tmp_path):
    from transformers import DINOv3ViTModel

    from catviz.perception.hub import load_frozen
    from tests._random_perception import save_random_dinov3

    folder = save_random_dinov3(tmp_path / "enc")
    (folder / "model.safetensors").unlink()
    marker = tmp_path / "pwned"
    torch.save({"trap": _Trap(marker)}, folder / "pytorch_model.bin")
    with pytest.raises(CatvizError, match="safetensors weights only") as err:
        load_frozen(DINOv3ViTModel, str(folder), torch.float32, "DINOv3 encoder", "--encoder")
    assert "\n" not in str(err.value) and not marker.exists()


def _resave(ckpt: Path, edit) -> None:
    """Rewrite the checkpoint's tensors through ``edit`` and its config's hash to match
    (a hash says the file is the one saved, not that its numbers are sane)."""
    from safetensors.torch import load_file, save_file

    tensors = load_file(str(ckpt / WEIGHTS_FILE))
    edit(tensors)
    save_file(tensors, str(ckpt / WEIGHTS_FILE))
    meta = json.loads((ckpt / CONFIG_FILE).read_text())
    meta["weights"]["sha256"] = file_sha256(ckpt / WEIGHTS_FILE)
    (ckpt / CONFIG_FILE).write_text(json.dumps(meta))


def test_nan_weights_with_a_matching_hash_are_refused_at_load(tmp_path):
    ckpt = save_untrained(tmp_path / "ckpt", lite_preset(load_profiles()), seed=0)
    from_pretrained(ckpt)

    def poison(tensors: dict) -> None:
        name = next(k for k, t in tensors.items() if k.startswith("cat.") and t.is_floating_point())
        tensors[name] = tensors[name].clone()
        tensors[name].view(-1)[0] = float("nan")

    _resave(ckpt, poison)
    with pytest.raises(CatvizError, match=r"hold NaN or infinite values .*train again"):
        from_pretrained(ckpt)


def test_config_json_fields_of_the_wrong_type_are_one_line(tmp_path):
    ckpt = save_untrained(tmp_path / "ckpt", lite_preset(load_profiles()), seed=0)
    meta = json.loads((ckpt / CONFIG_FILE).read_text())
    for edit, message in (
        (lambda m: m["cat"].update(feat_dim="64"), r"cat\.feat_dim: '64' is not an integer"),
        (lambda m: m["cat"].update(feat_dim=64.0), r"cat\.feat_dim: 64\.0 is not an integer"),
        (lambda m: m["cat"].update(feat_dim=True), r"cat\.feat_dim: True is not an integer"),
        (lambda m: m["encoder"].update(depth_max_m=float("nan")), r"depth_max_m: nan is not"),
        (lambda m: m["cat"].update(conditioning="film"), r"conditioning: 'film' is not one of"),
        (lambda m: m.update(cat=[1, 2]), r"'cat' must be an object"),
        (lambda m: m.update(profiles=[]), r"profiles must be an object"),
        (lambda m: m.update(weights=7), r"SHA-256 .* does not match"),
        (lambda m: m["cat"]["profile_names"].__setitem__(0, "../x"), r"a name must be"),
    ):
        broken = json.loads(json.dumps(meta))
        edit(broken)
        (ckpt / CONFIG_FILE).write_text(json.dumps(broken))
        with pytest.raises(CatvizError, match=message) as err:
            from_pretrained(ckpt)
        assert "\n" not in str(err.value)
