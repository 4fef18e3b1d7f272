"""Numbers read from outside catviz (flags, the config file, profiles, checkpoints, a
VLM's answer): one check for all of them, before any of them is used.

A number is a real ``int`` or ``float``: not a boolean (TOML's ``true`` would read as 1),
not a string of digits (``"0.5"`` in JSON), finite (NaN passes every ``<``/``>`` check and
then spreads through every map), and within the range of what it measures. The upper
bounds are generous for any robot, and keep a value such as ``--horizon-s 1e300`` from
overflowing when it becomes nanoseconds.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import types
import typing
from collections.abc import Callable
from typing import Any

from catviz.core.errors import CatvizError

# A duration or time offset, seconds: 1e6 s is 11.6 days of recording (nanoseconds of it
# fit an int64 ~9000 times over).
MAX_SECONDS = 1e6
# A length on the robot or in its world, metres.
MAX_METRES = 1e4


def number_problem(
    value: object,
    *,
    low: float = -math.inf,
    high: float = math.inf,
    open_low: bool = False,
    integer: bool = False,
) -> str | None:
    """What is wrong with ``value`` as a number in [low, high] (``(low, high]`` with
    ``open_low``; an ``int`` with ``integer``), in words; None when nothing is."""
    kinds = (int,) if integer else (int, float)
    if isinstance(value, bool) or not isinstance(value, kinds):
        return f"{value!r:.40} is not {'an integer' if integer else 'a number'}"
    v = float(value)
    if not math.isfinite(v):
        return f"{value} is not finite"
    if v < low or v > high or (open_low and v == low):
        lo = "" if math.isinf(low) else f"{'>' if open_low else '>='} {low:g}"
        hi = "" if math.isinf(high) else f"<= {high:g}"
        return f"{value:g} must be {' and '.join(b for b in (lo, hi) if b)}"
    return None


def number(value: object, where: str, **bounds: float | bool) -> float:
    """``value`` as a float when :func:`number_problem` finds nothing, else one line
    ``<where>: <what is wrong>`` (``where`` names the file or flag and the key)."""
    problem = number_problem(value, **bounds)  # type: ignore[arg-type]
    if problem is not None:
        raise CatvizError(f"{where}: {problem}")
    return float(value)  # type: ignore[arg-type]


def typed_problems(cls: type, raw: dict[str, Any], where: str = "") -> list[str]:
    """Every value of ``raw`` (JSON or TOML for the dataclass ``cls``) that is not of its
    field's declared type, and every key ``cls`` does not have, as ``where.key: what``
    lines. Types: ``int``, ``float`` (an int is fine, a boolean never), ``str``, ``bool``,
    ``None`` in a union, ``Literal[...]``, and ``tuple[T, ...]``/``tuple[T, T]`` of them
    (a JSON list). Numbers must be finite; ranges are the caller's."""
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    prefix = f"{where}." if where else ""
    problems = [
        f"{prefix}{k}: unknown key (known: {', '.join(sorted(names))})"
        for k in raw
        if k not in names
    ]
    for key in names & set(raw):
        problem = _type_problem(raw[key], hints[key])
        if problem is not None:
            problems.append(f"{prefix}{key}: {problem}")
    return problems


def _type_problem(value: object, hint: object) -> str | None:
    """What is wrong with ``value`` as a ``hint`` (see :func:`typed_problems`), or None."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        found = [_type_problem(value, a) for a in args]
        return None if None in found else f"{value!r:.40} is not {_type_name(hint)}"
    if origin is typing.Literal:
        return (
            None
            if value in args and not isinstance(value, bool)
            else (f"{value!r:.40} is not one of {', '.join(map(repr, args))}")
        )
    if origin is tuple:
        if not isinstance(value, list | tuple):
            return f"{value!r:.40} is not a list"
        items = args[:1] * len(value) if len(args) == 2 and args[1] is Ellipsis else args
        if len(items) != len(value):
            return f"has {len(value)} values, not {len(items)}"
        for i, (v, a) in enumerate(zip(value, items, strict=True)):
            problem = _type_problem(v, a)
            if problem is not None:
                return f"[{i}]: {problem}"
        return None
    if hint is type(None):
        return None if value is None else f"{value!r:.40} is not null"
    if hint is bool:
        return None if isinstance(value, bool) else f"{value!r:.40} is not true/false"
    if hint is int:
        return number_problem(value, integer=True)
    if hint is float:
        return number_problem(value)
    if hint is str:
        return None if isinstance(value, str) else f"{value!r:.40} is not a string"
    return None  # a type this check does not know: left to the dataclass


def _type_name(hint: object) -> str:
    args = typing.get_args(hint)
    return " or ".join("null" if a is type(None) else getattr(a, "__name__", str(a)) for a in args)


def finite_flags(command: Callable[..., Any]) -> Callable[..., Any]:
    """``command`` (a typer command function) that first refuses every float flag that is
    NaN or infinite with one line naming the flag: click's ranges let NaN through (every
    comparison with it is false), and ``--start-y nan`` would reach the planner."""
    if getattr(command, "__catviz_finite__", False):
        return command
    hints = typing.get_type_hints(command, include_extras=True)
    flags = {name: _flag_name(name, hint) for name, hint in hints.items()}

    @functools.wraps(command)
    def checked(*args: Any, **kwargs: Any) -> Any:
        for name, value in kwargs.items():
            values = value if isinstance(value, list | tuple) else (value,)
            if any(isinstance(v, float) and not math.isfinite(v) for v in values):
                raise CatvizError(f"{flags.get(name, name)} {value}: must be a finite number")
        return command(*args, **kwargs)

    checked.__catviz_finite__ = True  # type: ignore[attr-defined]
    return checked


def _flag_name(name: str, hint: object) -> str:
    """The option's first spelling (``--max-frames``) from its typer.Option, else the
    name typer gives it."""
    for meta in getattr(hint, "__metadata__", ()):
        decls = [d for d in getattr(meta, "param_decls", None) or () if d.startswith("--")]
        if decls:
            return decls[0].split("/")[0]
    return "--" + name.replace("_", "-")
