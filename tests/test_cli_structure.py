"""The shape of ``catviz/cli/`` (issue 27): one module per command whose body builds one
request (a dataclass of the library package that owns the work) and makes one library
call, and every option that several commands share declared once, in
``catviz/cli/options.py``.

Read from the source with ``ast`` (nothing is imported), like tests/test_layers.py.
"""

from __future__ import annotations

import ast
from collections import defaultdict
from pathlib import Path

CLI = Path(__file__).resolve().parents[1] / "catviz" / "cli"
PACKAGE = CLI.parent
NOT_COMMANDS = {"__init__.py", "__main__.py", "app.py", "options.py"}

#: Flags declared in more than one command module (or in one and options.py) because their
#: meaning is each command's own; a flag that means the same everywhere belongs in options.py.
COMMAND_OWN = {
    "--out": "what a command writes differs per command",
    "--every": "frames kept for training, evaluation, export or labelling",
    "--seed": "layout, render, training or sampling seed",
    "--profile": "the profile that drives, is scored, labels or is derived",
    "--frames": "synth: frames rendered; profiles derive: frames sampled",
    "--rate": "synth: camera Hz; drive: control steps per second",
    "--scene": "synth: the scene rendered; drive: the scene type driven in",
    "--real": "train: recordings trained on (repeatable); eval: the one recording scored",
    "--recordings": "a folder (ablate), a recording or folder (train), bags to sample (derive)",
    "--resume": "train: the saved epoch; drive: the trial records",
    "--constant-map": "eval: score the baseline (a switch); drive: the map file",
    "--profiles": "drive --trials: the profiles that drive (options: the ones the model scores)",
    "--robot": "synth: the robot whose route is rendered (options: the one that recorded)",
    "--labels": "replay: one labels folder to show (options: the labels root to train on)",
}


def _commands() -> list[tuple[Path, ast.FunctionDef]]:
    """Every public function of a command module: the commands."""
    out = []
    for path in sorted(CLI.glob("*.py")):
        if path.name in NOT_COMMANDS:
            continue
        tree = ast.parse(path.read_text())
        out += [(path, f) for f in tree.body if isinstance(f, ast.FunctionDef)]
    return [(p, f) for p, f in out if not f.name.startswith("_")]


def _declared_flags(tree: ast.AST) -> set[str]:
    """The flags of every ``typer.Option(...)`` in ``tree``: its names, or for an option
    without names the parameter's (``max_frames`` -> ``--max-frames``)."""
    flags: set[str] = set()
    params = {
        id(call): arg.arg
        for fn in ast.walk(tree)
        if isinstance(fn, ast.FunctionDef)
        for arg in fn.args.args + fn.args.kwonlyargs
        if arg.annotation is not None
        for call in ast.walk(arg.annotation)
        if isinstance(call, ast.Call)
    }
    for node in ast.walk(tree):
        if not (isinstance(node, ast.Call) and getattr(node.func, "attr", "") == "Option"):
            continue
        names = [
            a.value
            for a in node.args
            if isinstance(a, ast.Constant) and isinstance(a.value, str) and a.value.startswith("-")
        ]
        if not names and id(node) in params:
            names = ["--" + params[id(node)].replace("_", "-")]
        for name in names:
            flags |= {n for n in name.split("/") if n.startswith("--")}
    return flags


def test_every_shared_option_is_declared_once():
    where: dict[str, list[str]] = defaultdict(list)
    for path in sorted(CLI.glob("*.py")):
        if path.name not in {"__init__.py", "__main__.py", "app.py"}:
            for flag in _declared_flags(ast.parse(path.read_text())):
                where[flag].append(path.name)
    twice = {f: mods for f, mods in where.items() if len(mods) > 1 and f not in COMMAND_OWN}
    assert not twice, f"declare these once in catviz/cli/options.py: {twice}"
    # the scan sees what it must: --threads is one declaration, in options.py
    assert where["--threads"] == ["options.py"] and "--out" in where


def _request_class(path: Path, fn: ast.FunctionDef, name: str) -> tuple[str, ast.ClassDef]:
    """Where the command imports ``name`` from, and its class definition there."""
    for st in fn.body:
        if isinstance(st, ast.ImportFrom) and any(a.name == name for a in st.names):
            assert st.module and not st.module.startswith("catviz.cli"), (path.name, st.module)
            source = PACKAGE.parent / Path(*st.module.split("."))
            source = source / "__init__.py" if source.is_dir() else source.with_suffix(".py")
            for node in ast.parse(source.read_text()).body:
                if isinstance(node, ast.ClassDef) and node.name == name:
                    return st.module, node
            raise AssertionError(f"{name} is not defined in {st.module}")
    raise AssertionError(f"{path.name}:{fn.name}: {name} is not imported in its body")


def test_a_command_body_builds_one_request_and_makes_one_library_call():
    commands = _commands()
    assert len(commands) >= 14  # every command and group member is seen
    for path, fn in commands:
        where = f"{path.name}:{fn.name}"
        work = [
            st
            for st in fn.body
            if not isinstance(st, ast.Import | ast.ImportFrom)
            and not (isinstance(st, ast.Expr) and isinstance(st.value, ast.Constant))
        ]
        *before, call = work
        # only the recording options' config may be built first (it goes into the request)
        for st in before:
            assert isinstance(st, ast.Assign) and isinstance(st.value, ast.Call), where
            assert ast.unparse(st.value.func).endswith("recording_config"), where
        assert isinstance(call, ast.Expr) and isinstance(call.value, ast.Call), where
        args = call.value.args
        assert len(args) == 1 and not call.value.keywords, f"{where}: one argument, a request"
        request = args[0]
        assert isinstance(request, ast.Call) and isinstance(request.func, ast.Name), where
        assert request.func.id.endswith("Request"), f"{where}: {request.func.id}"
        module, cls = _request_class(path, fn, request.func.id)
        decorators = [ast.unparse(d) for d in cls.decorator_list]
        assert any(d.startswith("dataclass") for d in decorators), f"{module}.{cls.name}"
