"""Rewrite catviz's imports and references after the issue-27 module moves.

Reads the moves from ``/work/notes/s2/moves.txt`` style lines (``old.dotted -> new.dotted``,
given here in MOVES so the script stands alone) and rewrites, in every file given (or every
tracked text file of the checkout when none is given):

- dotted names: ``catviz.eval.metrics`` -> ``catviz.scoring.metrics`` (whole names only:
  ``catviz.viz.paths`` is not ``catviz.paths``), in imports, strings and docstrings alike;
- file paths: ``catviz/eval/metrics.py`` -> ``catviz/scoring/metrics.py``;
- ``from catviz import atomic`` -> ``from catviz.core import atomic``;
- the dataset catalogue's names, which left ``catviz.synth`` for ``catviz.catalog``:
  ``from catviz.synth import A, B`` is split by name, ``catviz.synth.TEST_SPLIT`` renamed;
- ``python -m catviz.experiments.X`` -> ``python experiments/X.py`` (the scripts left the
  package).

Historical records (results/*.json, checkpoint config.json) are left as they were written.
Run it from the checkout root, then ``ruff check --fix --select I . && ruff format .``::

    python tools/rewrite_imports.py            # every tracked file
    python tools/rewrite_imports.py FILE ...   # just these (e.g. another branch's new files)
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

# old dotted module -> new dotted module (one per line in moves.txt)
MOVES: dict[str, str] = {
    "catviz.errors": "catviz.core.errors",
    "catviz.atomic": "catviz.core.atomic",
    "catviz.hashing": "catviz.core.hashing",
    "catviz.paths": "catviz.core.paths",
    "catviz.values": "catviz.core.values",
    "catviz.console": "catviz.core.console",
    "catviz.procs": "catviz.core.procs",
    "catviz.threads": "catviz.core.threads",
    "catviz.provenance": "catviz.core.provenance",
    "catviz.topics": "catviz.core.topics",
    "catviz.terrain": "catviz.core.terrain",
    "catviz.assets": "catviz.core.assets",
    "catviz.fanout": "catviz.jobs.fanout",
    "catviz.recordings": "catviz.io.recordings",
    "catviz.scores": "catviz.scoring.overlap",
    "catviz.eval.metrics": "catviz.scoring.metrics",
    "catviz.eval.masks": "catviz.scoring.positives",
    "catviz.eval.export": "catviz.export.npz",
    "catviz.experiments.ablate": "catviz.eval.ablation",
    "catviz.experiments.commands": "catviz.eval.ablate_command",
    "catviz.experiments.reproduce": "experiments.reproduce",
    "catviz.experiments.table4": "experiments.table4",
    "catviz.experiments.length": "experiments.length",
}
# names that left a module for another (the module itself stays)
NAME_MOVES: dict[str, tuple[str, set[str]]] = {
    "catviz.synth": (
        "catviz.catalog",
        {
            "RECORDINGS_DIR",
            "BundledRun",
            "BUNDLED_RUNS",
            "TEST_SPLIT",
            "DEMO_PAIR",
            "DEFAULT_DEMO_RECORDING",
            "DEMO_PROFILES",
            "split_of",
            "SCENE_NAMES",
            "TRAIN_SCENES",
            "HELD_OUT_SCENE",
            "SPLIT_NAMES",
            "SPLIT_SEED_BASE",
            "SPLIT_ROBOTS",
            "DEFAULT_SPLIT_SEEDS",
            "SplitRun",
            "split_run_name",
            "split_scenes",
            "split_runs",
            "split_of_run_name",
            "default_split_dir",
        },
    ),
}
TEXT_SUFFIXES = {".py", ".md", ".toml", ".cfg", ".txt", ".in", ".yaml", ".yml", ""}
SKIP = re.compile(r"(^|/)(results/.*\.json|config\.json|\.git/)")


def _dotted(old: str) -> re.Pattern[str]:
    return re.compile(rf"(?<![\w.]){re.escape(old)}(?![\w])")


def _path(old: str) -> re.Pattern[str]:
    return re.compile(rf"(?<![\w./]){re.escape(old.replace('.', '/'))}(?=\.py|/|\b)")


_FROM_IMPORT = re.compile(
    r"^(?P<indent>[ \t]*)from (?P<mod>catviz\.\w+) import (?P<names>\([^)]*\)|[^\n]*)$",
    re.MULTILINE,
)


def _split_from_imports(text: str) -> str:
    """``from catviz.synth import A, raycast`` -> one import per owning module."""

    def fix(m: re.Match[str]) -> str:
        mod = m["mod"]
        if mod not in NAME_MOVES:
            return m.group(0)
        new_mod, moved = NAME_MOVES[mod]
        raw = m["names"].strip().strip("()")
        raw = re.sub(r"#[^\n]*", "", raw)
        names = [n.strip() for n in raw.replace("\n", " ").split(",") if n.strip()]
        stay = [n for n in names if n.split(" as ")[0].strip() not in moved]
        go = [n for n in names if n.split(" as ")[0].strip() in moved]
        if not go:
            return m.group(0)
        lines = []
        if go:
            lines.append(f"{m['indent']}from {new_mod} import {', '.join(go)}")
        if stay:
            lines.append(f"{m['indent']}from {mod} import {', '.join(stay)}")
        return "\n".join(lines)

    return _FROM_IMPORT.sub(fix, text)


def rewrite(text: str) -> str:
    text = _split_from_imports(text)
    for old, new in MOVES.items():
        if old.startswith("catviz.experiments."):
            script = new.replace(".", "/") + ".py"
            text = re.sub(rf"python -m {re.escape(old)}(?![\w])", f"python {script}", text)
        text = _dotted(old).sub(new, text)
        text = _path(old).sub(new.replace(".", "/"), text)
        # from catviz import atomic -> from catviz.core import atomic
        parent, _, leaf = old.rpartition(".")
        new_parent, _, new_leaf = new.rpartition(".")
        text = re.sub(
            rf"^(\s*)from {re.escape(parent)} import {leaf}(\s|$)",
            rf"\1from {new_parent} import {new_leaf}"
            + ("" if leaf == new_leaf else f" as {leaf}")
            + r"\2",
            text,
            flags=re.MULTILINE,
        )
    for mod, (new_mod, moved) in NAME_MOVES.items():
        for name in moved:
            text = re.sub(rf"(?<![\w.]){re.escape(mod)}\.{name}(?![\w])", f"{new_mod}.{name}", text)
    return text


def files(args: list[str]) -> list[Path]:
    if args:
        return [Path(a) for a in args]
    out = subprocess.run(["git", "ls-files"], capture_output=True, text=True, check=True)
    return [Path(p) for p in out.stdout.splitlines()]


def main(argv: list[str]) -> int:
    changed = 0
    for path in files(argv):
        if path.suffix not in TEXT_SUFFIXES or SKIP.search(str(path)) or not path.is_file():
            continue
        if path.name == "rewrite_imports.py":
            continue
        try:
            text = path.read_text()
        except UnicodeDecodeError:
            continue
        new = rewrite(text)
        if new != text:
            path.write_text(new)
            changed += 1
    print(f"rewrote {changed} file(s)")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
