"""Provenance written into shipped files carries no folder of the machine that ran it."""

import sys

from catviz.core.assets import REPO_ROOT
from catviz.core.provenance import command_line, portable_arg, portable_path


def test_absolute_paths_become_relative_or_elided() -> None:
    inside = str(REPO_ROOT / "model" / "cat-lite")
    assert portable_arg(inside) == "model/cat-lite"
    assert portable_arg("/somewhere/else/work") == ".../work"
    assert portable_arg("--work=/somewhere/else/work") == "--work=.../work"
    for kept in ("--no-bf16", "out/work", "3", "--every=4", "a=/b"):
        assert portable_arg(kept) == kept


def test_paths_in_provenance_are_relative_inside_the_checkout_else_kept() -> None:
    assert portable_path(REPO_ROOT / "model" / "cat-lite") == "model/cat-lite"
    assert portable_path("/somewhere/else/kitti-street") == "/somewhere/else/kitti-street"
    assert portable_path("labels") == "labels"  # relative: as given


def test_command_line_has_no_machine_path(monkeypatch) -> None:
    script = str(REPO_ROOT / "experiments" / "table4.py")
    argv = [script, "--out", str(REPO_ROOT / "model" / "cat-lite"), "--work", "/tmp/x/w"]
    monkeypatch.setattr(sys, "argv", argv)
    assert command_line() == ("python experiments/table4.py --out model/cat-lite --work .../w")
