"""The training loop on a tiny model: loss goes down, seeds and resume reproduce a run,
and a two-process gloo DDP run equals the one-process run."""

from pathlib import Path

import numpy as np
import pytest
import torch
import torch.multiprocessing as mp
from safetensors.torch import load_file, save_file

from catviz.cat.model import CATConfig, CATModel
from catviz.train.dataset import RecordingData, split_frames
from catviz.train.loop import TrainConfig, TrainData, train, write_csv
from catviz.train.losses import LossConfig

N = 32  # tiny model: grid 2 -> 32 x 32 output
VECTORS = {
    "wheeled": (1.0, 0.8, 0.6, 0.5, 0.1, 0.0, 0.05, 0.1, 0.0, 0.0),
    "legged": (1.0, 0.9, 0.9, 0.8, 0.5, 0.9, 0.6, 0.3, 0.0, 0.0),
    "differential": (1.0, 0.5, 0.3, 0.2, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
}


def tiny_config() -> CATConfig:
    return CATConfig(
        enc_dim=8,
        fused_dim=8,
        feat_dim=8,
        grid=2,
        decoder_channels=(8, 8, 8, 8),
        spade_hidden=8,
        profile_names=tuple(VECTORS),
        profile_vectors=tuple(VECTORS.values()),
    )


def tiny_recording(name: str, robot: str, n: int, seed: int) -> RecordingData:
    """Frames whose lower half is paved ground (the path), upper half wall."""
    g = torch.Generator().manual_seed(seed)
    f_vis = torch.randn(n, 2, 2, 16, generator=g)
    f_vis[:, 1, :, :4] += 2.0  # the bottom patches look different: learnable
    logits = torch.randn(n, 10, 8, 8, generator=g)
    logits[:, 0, 4:] += 4.0  # paved below
    logits[:, 9, :4] += 4.0  # wall above
    logits[:, 6, 4:, :2] += 6.0  # rocks in the lower left: demoted for wheeled
    semantic = torch.softmax(logits, dim=1)
    traj = torch.zeros(n, N, N, dtype=torch.bool)
    traj[:, 20:, 10:22] = True
    buffered = torch.zeros_like(traj)
    buffered[:, 18:, 8:24] = True
    dense = torch.zeros_like(traj)
    dense[:, 16:, :] = True
    return RecordingData(
        name=name,
        path=Path(name),
        robot=robot,
        frame_index=np.arange(n),
        stamp_ns=np.arange(n) * 10**8,
        f_vis=f_vis,
        semantic=semantic,
        traj=traj,
        buffered=buffered,
        dense=dense,
        gt_traversable={"wheeled": dense.clone()},
    )


def tiny_data() -> TrainData:
    recs = [
        tiny_recording("a_wheeled", "wheeled", 6, 1),
        tiny_recording("b_legged", "legged", 6, 2),
    ]
    train_refs, val_refs = split_frames(recs, 0.3)
    return TrainData(recs, train_refs, val_refs)


def tiny_train_config(**kw) -> TrainConfig:
    base = dict(
        epochs=2,
        batch_size=4,
        lr=3e-3,
        seed=3,
        loss=LossConfig(traj_positives=32, traj_negatives=64, mask_positives=32, mask_negatives=64),
    )
    base.update(kw)
    return TrainConfig(**base)


def fresh_model(seed: int = 0) -> CATModel:
    torch.manual_seed(seed)
    return CATModel(tiny_config())


def state(model: CATModel) -> dict[str, torch.Tensor]:
    return {k: v.detach().clone() for k, v in model.state_dict().items()}


def test_a_few_steps_lower_the_loss():
    data = tiny_data()
    assert len(data.train) == 8 and len(data.val) == 4  # first 30 % of each run validates
    result = train(
        fresh_model(), data, tiny_train_config(epochs=6), progress=False, log=lambda s: None
    )
    steps = [s["total"] for s in result.history["steps"]]
    assert len(steps) == 12
    assert np.mean(steps[-3:]) < 0.7 * np.mean(steps[:3])
    last = result.history["epochs"][-1]
    assert {"val_loss", "wheeled/gt_auroc", "legged/path_auroc", "wheeled/mean_trav"} <= set(last)


def test_fixed_seed_reproduces_and_resume_continues_exactly(tmp_path):
    data = tiny_data()
    full = train(
        fresh_model(),
        data,
        tiny_train_config(),
        tmp_path / "full",
        progress=False,
        log=lambda s: None,
    )
    again = train(
        fresh_model(), data, tiny_train_config(), None, progress=False, log=lambda s: None
    )
    for k, v in state(full.model).items():
        assert torch.equal(v, state(again.model)[k]), k
    # interrupted after the first epoch (of two: the cosine schedule spans both), then
    # resumed for the second
    per_epoch = len(data.train) // tiny_train_config().batch_size
    train(
        fresh_model(),
        data,
        tiny_train_config(max_steps=per_epoch),
        tmp_path / "part",
        progress=False,
        log=lambda s: None,
    )
    resumed = train(
        fresh_model(seed=99),
        data,
        tiny_train_config(),
        tmp_path / "part",
        resume=True,
        progress=False,
        log=lambda s: None,
    )
    for k, v in state(full.model).items():
        assert torch.allclose(v.float(), state(resumed.model)[k].float(), atol=1e-6), k
    curves = (tmp_path / "part" / "curves.csv").read_text().splitlines()
    assert len(curves) == 3 and curves[0].startswith("epoch,step,seconds")
    assert (tmp_path / "full" / "steps.csv").is_file()


def test_write_csv_is_atomic_and_takes_new_columns(tmp_path):
    p = tmp_path / "c.csv"
    write_csv(p, [{"a": 1, "b": 0.5}, {"a": 2, "c": "x"}])
    assert p.read_text().splitlines() == ["a,b,c", "1,0.5,", "2,,x"]
    assert [q.name for q in tmp_path.iterdir()] == ["c.csv"]


def ddp_config() -> TrainConfig:
    # Biases that feed a BatchNorm have a zero true gradient; with Adam's default eps their
    # rounding noise (which depends on the reduction order) becomes steps of ~lr. A larger
    # eps keeps those parameters still, so the comparison sees the real dynamics.
    return tiny_train_config(adam_eps=1e-2)


def _ddp_worker(rank: int, world: int, rdv: str, out: str) -> None:
    import torch.distributed as dist

    torch.set_num_threads(1)
    dist.init_process_group("gloo", init_method=rdv, rank=rank, world_size=world)
    try:
        result = train(
            fresh_model(), tiny_data(), ddp_config(), None, progress=False, log=lambda s: None
        )
        if rank == 0:
            losses = torch.tensor([s["total"] for s in result.history["steps"]])
            save_file(
                {**{k: v.contiguous() for k, v in state(result.model).items()}, "_losses": losses},
                out,
            )
        # every rank ends with the same prototypes and weights
        z = result.model.prototypes.clone()
        zs = [torch.zeros_like(z) for _ in range(world)]
        dist.all_gather(zs, z)
        assert torch.equal(zs[0], zs[1])
    finally:
        dist.destroy_process_group()


def test_gloo_ddp_two_processes_match_one_process(tmp_path):
    torch.set_num_threads(1)
    one = train(fresh_model(), tiny_data(), ddp_config(), None, progress=False, log=lambda s: None)
    out = tmp_path / "ddp.safetensors"
    mp.spawn(_ddp_worker, args=(2, f"file://{tmp_path / 'rdv'}", str(out)), nprocs=2, join=True)
    ddp = load_file(str(out))
    losses = ddp.pop("_losses")
    assert losses.tolist() == pytest.approx([s["total"] for s in one.history["steps"]], rel=1e-5)
    ref = state(one.model)
    assert set(ddp) == set(ref)
    for k, v in ref.items():
        if v.is_floating_point():
            assert torch.allclose(v, ddp[k], atol=2e-5, rtol=1e-4), (k, (v - ddp[k]).abs().max())
        else:
            assert torch.equal(v, ddp[k]), k
    # training moved the weights, so the comparison is not trivially between inits
    assert not torch.allclose(ref["fuse.weight"], state(fresh_model())["fuse.weight"])


def test_device_choice_and_backend():
    from catviz.core.errors import CatvizError
    from catviz.train.commands import backend_for, resolve_device

    assert resolve_device("cpu") == torch.device("cpu")
    assert backend_for(torch.device("cpu")) == "gloo"
    assert backend_for(torch.device("cuda", 1)) == "nccl"
    with pytest.raises(CatvizError, match="choose auto, cpu or cuda"):
        resolve_device("tpu")
    if torch.cuda.is_available():  # pragma: no cover - no GPU on this machine or in CI
        assert resolve_device("auto").type == "cuda"
    else:
        assert resolve_device("auto") == torch.device("cpu")
        with pytest.raises(CatvizError, match="torch sees no CUDA GPU"):
            resolve_device("cuda")


def test_bf16_is_fast_only_on_a_cpu_with_bf16_units(monkeypatch):
    import argparse

    from catviz.train.loop import bf16_is_fast
    from experiments.reproduce import resolve_bf16

    cpu = torch.device("cpu")
    monkeypatch.setattr(torch.cpu, "_is_amx_tile_supported", lambda: False, raising=False)
    monkeypatch.setattr(torch.cpu, "_is_avx512_bf16_supported", lambda: False, raising=False)
    assert not bf16_is_fast(cpu)
    unset = argparse.Namespace(bf16=None)
    resolve_bf16(unset)
    assert unset.bf16 is False
    monkeypatch.setattr(torch.cpu, "_is_avx512_bf16_supported", lambda: True)
    assert bf16_is_fast(cpu)
    monkeypatch.delattr(torch.cpu, "_is_avx512_bf16_supported")
    assert not bf16_is_fast(cpu)  # a torch without the check: no
    monkeypatch.setattr(torch.cpu, "_is_amx_tile_supported", lambda: True)
    assert bf16_is_fast(cpu)
    unset = argparse.Namespace(bf16=None)
    resolve_bf16(unset)
    assert unset.bf16 is True
    chosen = argparse.Namespace(bf16=False)
    resolve_bf16(chosen)  # what the user asked for is kept
    assert chosen.bf16 is False


def test_a_diverging_run_stops_with_one_line_and_saves_nothing(tmp_path):
    from catviz.core.errors import CatvizError

    with pytest.raises(CatvizError, match=r"training diverged at epoch 0, step \d+: .*--lr"):
        train(
            fresh_model(),
            tiny_data(),
            tiny_train_config(lr=1e30),
            tmp_path / "run",
            progress=False,
            log=lambda s: None,
        )
    assert not list((tmp_path / "run").glob("state.*"))  # no state to resume NaN from


def test_a_damaged_training_state_is_one_line_on_resume(tmp_path):
    from catviz.core.errors import CatvizError

    data = tiny_data()
    per_epoch = len(data.train) // tiny_train_config().batch_size
    run = tmp_path / "part"
    train(
        fresh_model(),
        data,
        tiny_train_config(max_steps=per_epoch),
        run,
        progress=False,
        log=lambda s: None,
    )
    state_dir = next(p.parent for p in run.rglob("state.json"))
    good_json = (state_dir / "state.json").read_bytes()
    good_weights = (state_dir / "state.safetensors").read_bytes()
    for name, damaged in (
        ("state.json", good_json[: len(good_json) // 2]),  # torn by a full disk
        ("state.json", b"\xff\xfe not utf-8"),
        ("state.json", b'{"epoch": 0}'),
        ("state.safetensors", good_weights[: len(good_weights) // 2]),
    ):
        (state_dir / "state.json").write_bytes(good_json)
        (state_dir / "state.safetensors").write_bytes(good_weights)
        (state_dir / name).write_bytes(damaged)
        with pytest.raises(CatvizError, match="the training state cannot be resumed") as err:
            train(
                fresh_model(),
                data,
                tiny_train_config(),
                run,
                resume=True,
                progress=False,
                log=lambda s: None,
            )
        assert "\n" not in str(err.value), name
