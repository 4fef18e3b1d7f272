"""Every ``catviz`` command line the reproduce recipe builds is one the CLI accepts.

The recipe runs each stage in a fresh interpreter, so an option renamed or dropped in the
CLI would only show an hour into a run (it did: ``label --no-progress``). Here each
command line is parsed, not run, by catviz's own Typer app."""

import math
from pathlib import Path

import pytest
import typer
from typer.main import get_command

from experiments.reproduce import (
    eval_real_args,
    eval_split_args,
    label_real_args,
    synth_split_args,
)
from tests._cli import cli_app


def parse(args: list[str]) -> typer.Context:
    """The context ``catviz ARGS`` would run its command with (nothing is run)."""
    group = get_command(cli_app())
    parent = typer.Context(group, info_name="catviz")
    command = group.get_command(parent, args[0])  # type: ignore[attr-defined]
    assert command is not None, f"no command {args[0]!r}"
    return command.make_context(args[0], args[1:], parent=parent)


def test_each_recipe_command_line_parses(tmp_path: Path) -> None:
    bag, ckpt, prior = tmp_path / "street", tmp_path / "model", tmp_path / "prior.npy"
    runs = [tmp_path / "a-s3000_wheeled", tmp_path / "a-s3000_legged"]
    for path in (bag, ckpt, *runs):
        path.mkdir()
    prior.write_bytes(b"")
    lines = [
        label_real_args(bag, "car", tmp_path / "labels"),
        eval_real_args(ckpt, bag, "car", tmp_path / "real"),
        synth_split_args("test", 2, tmp_path / "catworld"),
        eval_split_args(ckpt, runs, tmp_path / "eval", prior, 4),
    ]
    for line in lines:
        ctx = parse(line)
        if "--no-progress" in line:
            assert ctx.params["progress"] is False, line


def test_an_unknown_option_is_refused() -> None:
    with pytest.raises(Exception, match="No such option: --no-such-option"):
        parse(["label", "bag", "--out", "x", "--no-such-option"])


def test_head_from_starts_every_seed_from_that_head() -> None:
    from experiments.reproduce import parser, seed_init

    init, out, head = Path("init"), Path("out"), Path("street")
    assert [seed_init(s, init, out, None) for s in range(3)] == [init, out, out]
    assert [seed_init(s, init, out, head) for s in range(3)] == [head] * 3
    assert parser().parse_args(["--head-from", "street"]).head_from == head


def test_a_scored_seed_is_kept_only_while_its_checkpoint_is_there(tmp_path: Path) -> None:
    from experiments.reproduce import seed_scored

    done, ckpt = tmp_path / "results" / "seed-1" / "seed.json", tmp_path / "seed-1"
    ckpt.mkdir()
    assert seed_scored(done, ckpt) is None  # never scored
    done.parent.mkdir(parents=True)
    done.write_text('{"dT_legged_only": 0.25, "ratio": null}\n')
    assert seed_scored(done, ckpt) is None  # scored, but its weights are gone
    (ckpt / "model.safetensors").write_bytes(b"")
    kept = seed_scored(done, ckpt)
    assert kept is not None and kept["dT_legged_only"] == 0.25
    assert math.isnan(kept["ratio"])  # stored as null (json_safe), read back as NaN
