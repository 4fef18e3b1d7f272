"""A wheel built from this checkout works from any folder, without the checkout.

The wheel is built from a copy of the files a build reads (so the checkout's own
``build/`` cannot leak into it), installed without its dependencies into a fresh venv that
sees this interpreter's site-packages through a ``.pth`` file (no network, no second
torch), and run from a folder outside the checkout: ``--version``, ``profiles show``,
``replay BAG`` with the shipped model and ``replay`` with no argument (the demo).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest
from _rrd import rows_per_entity

import catviz
from catviz.core.assets import OPTIONAL_WHEEL_FILES, REPO_ROOT, WHEEL_FILES
from tests._flatworld import FlatWorld, write_flat_bag

# What a build reads besides the package: setup.py copies WHEEL_FILES in.
BUILD_FILES = ("pyproject.toml", "setup.py", "MANIFEST.in", "README.md")
MAX_WHEEL_MB = 16  # the default checkpoint (~6.6 MB), the demo recording (~3.5 MB), not recordings/


def _run(*cmd: str | Path, cwd: Path, timeout: float = 240) -> subprocess.CompletedProcess:
    proc = subprocess.run(
        [str(c) for c in cmd],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=timeout,
        env={"PATH": "/usr/bin:/bin", "COLUMNS": "200", "HF_HUB_OFFLINE": "1"},
    )
    assert proc.returncode == 0, (cmd, proc.stdout[-2000:], proc.stderr[-2000:])
    return proc


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    src = tmp_path_factory.mktemp("src")
    shutil.copytree(
        REPO_ROOT / "catviz",
        src / "catviz",
        ignore=shutil.ignore_patterns("__pycache__", "_shipped"),
    )
    for name in BUILD_FILES:
        shutil.copy2(REPO_ROOT / name, src / name)
    for rel in (*WHEEL_FILES, *OPTIONAL_WHEEL_FILES):
        if (REPO_ROOT / rel).is_file():
            (src / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(REPO_ROOT / rel, src / rel)
    out = tmp_path_factory.mktemp("wheels")
    _run(
        sys.executable,
        "-m",
        "pip",
        "wheel",
        "--no-deps",
        "--no-build-isolation",
        "--no-index",
        "-q",
        "-w",
        out,
        src,
        cwd=out,
    )
    (built,) = out.glob("catviz-*.whl")
    return built


@pytest.fixture(scope="module")
def venv(wheel, tmp_path_factory) -> Path:
    """A fresh venv with the wheel installed; this environment's packages seen via .pth."""
    root = tmp_path_factory.mktemp("venv")
    _run(sys.executable, "-m", "venv", "--without-pip", root, cwd=root)
    python = root / "bin" / "python"
    # pip of this environment installs into the new one (--python), which at this point
    # sees only its own site-packages, so nothing of this environment is touched.
    _run(
        sys.executable,
        "-m",
        "pip",
        "--python",
        python,
        "install",
        "--no-deps",
        "--no-index",
        "-q",
        wheel,
        cwd=root,
    )
    purelib = _run(python, "-c", "import sysconfig; print(sysconfig.get_path('purelib'))", cwd=root)
    ours = {sysconfig.get_path("purelib"), sysconfig.get_path("platlib")}
    # A path line of a .pth is added to sys.path after the venv's own site-packages; .pth
    # files inside it (this checkout's editable install) are not run, so catviz comes
    # from the wheel.
    (Path(purelib.stdout.strip()) / "test-env.pth").write_text("\n".join(sorted(ours)) + "\n")
    return root


def test_the_wheel_carries_the_model_and_the_demo_only(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    for rel in WHEEL_FILES:
        assert f"catviz/_shipped/{rel.as_posix()}" in names, rel
    assert not any("/results/" in n for n in names), "a checkpoint's results in the wheel"
    recordings = {n.split("/")[3] for n in names if n.startswith("catviz/_shipped/recordings/")}
    assert recordings == {"street-kerb-s3000_legged"}
    assert wheel.stat().st_size < MAX_WHEEL_MB * 2**20


def test_installed_wheel_runs_outside_the_checkout(venv, tmp_path):
    bin_ = venv / "bin"
    where = _run(
        bin_ / "python", "-c", "import catviz.core.assets as a; print(a.ROOT)", cwd=tmp_path
    )
    root = Path(where.stdout.strip())
    assert root.is_relative_to(venv) and not root.is_relative_to(REPO_ROOT), root

    version = _run(bin_ / "catviz", "--version", cwd=tmp_path)
    assert version.stdout.strip() == f"catviz {catviz.__version__}"

    shown = _run(bin_ / "catviz", "profiles", "show", cwd=tmp_path)
    assert "wheeled" in shown.stdout and "legged" in shown.stdout

    # the user's own bag: the shipped model runs by default, for its profiles
    write_flat_bag(tmp_path / "mine.bag", "ros1", n_frames=4, world=FlatWorld(width=64, height=48))
    own = _run(
        bin_ / "catviz",
        "replay",
        "mine.bag",
        "--end",
        "1",
        "--save",
        "mine.rrd",
        "-q",
        cwd=tmp_path,
    )
    assert "not trained" not in own.stderr, own.stderr
    temporal, _ = rows_per_entity(tmp_path / "mine.rrd")
    assert temporal["/profiles/wheeled/traversability"] == temporal["/camera/rgb"] == 4

    # no argument: the demo recording the wheel ships, with the model
    demo = _run(bin_ / "catviz", "replay", "--end", "1", "--save", "demo.rrd", "-q", cwd=tmp_path)
    assert "saved demo.rrd" in demo.stdout
    temporal, _ = rows_per_entity(tmp_path / "demo.rrd")
    assert temporal["/camera/rgb"] >= 5
    assert temporal["/profiles/legged/traversability"] == temporal["/camera/rgb"]
    assert not [p for p in os.listdir(tmp_path) if p.startswith(".")], "temp files left"
