"""``catviz profiles derive``: a profile's traversability vector from a VLM.

Samples frames uniformly over the recordings (:mod:`catviz.vlm.frames`), asks the VLM
(:mod:`catviz.vlm.model`) the question of :mod:`catviz.vlm.prompt` several times,
parses each answer (:mod:`catviz.vlm.parse`) and takes the median per class
(:mod:`catviz.vlm.aggregate`). Writes, each atomically:

- ``out``: the profiles file with that profile's ``traversability`` table replaced (every
  other line kept as it was), checked by loading it back before it replaces anything;
- ``<out>.<profile>.vlm.json``: provenance: the VLM id, revision and commit, the prompt
  and its sha256, the frames used, every raw answer with its parsed scores or its error,
  the median, spread and flagged classes per class.

When no answer can be read, the provenance file is still written (the raw answers are
what a user needs to see) and the command fails with one line naming the first problem.

The command hands its flags over as a :class:`DeriveRequest` to :func:`run_derive`.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

from catviz.config import ReplayConfig
from catviz.core.atomic import atomic_write_bytes
from catviz.core.errors import CatvizError
from catviz.core.paths import check_output_file
from catviz.core.provenance import command_line, git_commit, json_safe
from catviz.core.terrain import TERRAIN_NAMES
from catviz.profiles import DEFAULT_PROFILES_PATH, load_profiles
from catviz.vlm.aggregate import ClassScore, aggregate
from catviz.vlm.frames import sample_frames
from catviz.vlm.parse import parse_answer
from catviz.vlm.prompt import build_prompt, prompt_hash
from catviz.vlm.show import bar

MAX_FRAMES = 64  # images one query shows the VLM, at most
MAX_SAMPLES = 32  # answers per query, at most


@dataclass(frozen=True)
class DeriveConfig:
    """frames: images sampled over the recordings; samples: answers per query (their
    median is the vector); seed: frame sampling and generation."""

    frames: int = 8
    samples: int = 3
    seed: int = 0
    max_new_tokens: int = 256
    temperature: float = 0.7


@dataclass(frozen=True, kw_only=True)
class DeriveRequest:
    """``catviz profiles derive``'s flags: the profile, the recordings to sample ``frames``
    images from, the VLM (hub id or folder, ``revision`` its hub revision), ``samples``
    answers per query, ``profiles_file`` None for the shipped one. The counts are checked
    when it is made; the files, by :func:`run_derive` before the VLM loads."""

    profile: str
    recordings: tuple[Path, ...]
    vlm: str
    description: str | None = None
    profiles_file: Path | None = None
    out: Path = Path("profiles-derived.toml")
    frames: int = 8
    samples: int = 3
    seed: int = 0
    revision: str | None = None

    def __post_init__(self) -> None:
        if not self.recordings:
            raise CatvizError("--recordings: name at least one recording to sample frames from")
        for flag, value, most in (
            ("--frames", self.frames, MAX_FRAMES),
            ("--samples", self.samples, MAX_SAMPLES),
        ):
            if not 1 <= value <= most:
                raise CatvizError(f"{flag} {value}: must be between 1 and {most}")

    def profiles_path(self) -> Path:
        """``--profiles-file``, or the shipped profiles."""
        return self.profiles_file or DEFAULT_PROFILES_PATH


def run_derive(req: DeriveRequest, log: Callable[[str], None] = print) -> dict[str, ClassScore]:
    """``catviz profiles derive``: check ``req.out`` (no input may be overwritten), derive
    the vector (:func:`derive_profile`), print one bar per class and what was written."""
    profiles_file = req.profiles_path()
    recordings = list(req.recordings)
    check_output_file(req.out, "--out", [*recordings, profiles_file])
    result = derive_profile(
        req.profile,
        recordings,
        req.vlm,
        profiles_file,
        req.out,
        DeriveConfig(frames=req.frames, samples=req.samples, seed=req.seed),
        description=req.description,
        revision=req.revision,
        log=log,
    )
    for cls, s in result.items():
        flag = "  (samples disagree)" if s.flagged else ""
        log(f"{cls:8s} {bar(s.median)}  spread {s.spread:.2f}{flag}")
    log(
        f"wrote {req.out} and {provenance_path(req.out, req.profile)}; use it with "
        f"--profiles-file {req.out}"
    )
    return result


def provenance_path(out: Path, profile: str) -> Path:
    return out.with_name(f"{out.name}.{profile}.vlm.json")


def with_vector(toml_text: str, profile: str, scores: dict[str, float]) -> str:
    """``toml_text`` with the ``[profiles.<profile>.traversability]`` table's body
    replaced by ``scores`` (two decimals, in class order); nothing else changes."""
    header = f"[profiles.{profile}.traversability]"
    # the table's own header line: not the same words in a comment or a string
    found = re.search(rf"^[ \t]*{re.escape(header)}[ \t]*(?:#[^\n]*)?$", toml_text, re.MULTILINE)
    if found is None:
        raise CatvizError(
            f"the profiles file has no {header} line to replace (write the table with that "
            "header on a line of its own)"
        )
    body = found.end()
    nxt = re.search(r"^\s*\[", toml_text[body:], re.MULTILINE)
    end = body + nxt.start() if nxt else len(toml_text)
    table = "\n".join(f"{name} = {scores[name]:.2f}" for name in TERRAIN_NAMES)
    return (
        toml_text[:body]
        + "\n"
        + table
        + "\n"
        + ("\n" if nxt else "")
        + toml_text[end:].lstrip("\n")
    )


def derive_profile(
    profile: str,
    recordings: list[Path],
    vlm: str,
    profiles_file: Path,
    out: Path,
    config: DeriveConfig = DeriveConfig(),
    description: str | None = None,
    revision: str | None = None,
    recording_config: ReplayConfig | None = None,
    runner=None,
    log: Callable[[str], None] = print,
) -> dict[str, ClassScore]:
    """Derive ``profile``'s vector (see the module docstring); returns the per-class
    median, spread and flag. ``runner``: an already loaded VlmRunner (else ``vlm`` is
    loaded)."""
    from catviz.vlm.model import VlmRunner

    profiles = load_profiles(profiles_file)
    if profile not in profiles:
        raise CatvizError(
            f"--profile {profile}: not in {profiles_file} (it has "
            f"{', '.join(profiles)}); add its table (geometry, description) "
            "first"
        )
    text_description = description or profiles[profile].description
    if not text_description:
        raise CatvizError(f"--profile {profile} has no description: pass --description")
    frames, unreadable = sample_frames(recordings, config.frames, config.seed, recording_config)
    if not frames:
        raise CatvizError("no frame could be sampled from the recordings (no colour images)")
    if unreadable:
        log(f"warning: {unreadable} sampled frame(s) could not be decoded and were left out")
    prompt = build_prompt(profile, text_description)
    runner = runner or VlmRunner.from_pretrained(vlm, revision)
    answers = runner.answers(
        prompt,
        [f.rgb for f in frames],
        config.samples,
        config.seed,
        config.max_new_tokens,
        config.temperature,
    )
    parsed, records = [], []
    for k, answer in enumerate(answers):
        try:
            p = parse_answer(answer)
        except CatvizError as exc:
            records.append({"sample": k, "answer": answer, "error": str(exc)})
            continue
        parsed.append(p.scores)
        records.append({"sample": k, "answer": answer, "scores": p.scores, "notes": p.notes})
    record = {
        "profile": profile,
        "description": text_description,
        "vlm": vlm,
        "revision": revision,
        "vlm_commit": runner.commit,
        "prompt": prompt,
        "prompt_sha256": prompt_hash(prompt),
        "config": asdict(config),
        "frames": [f.to_dict() for f in frames],
        "unreadable_frames": unreadable,
        "answers": records,
        "command": command_line(),
        "commit": git_commit(),
    }
    prov = provenance_path(out, profile)
    if not parsed:
        record["result"] = None
        atomic_write_bytes(prov, _json(record))
        raise CatvizError(
            f"no answer of {vlm} could be read ({records[0]['error']}); the "
            f"raw answers are in {prov}"
        )
    result = aggregate(parsed, TERRAIN_NAMES)
    record["result"] = {c: asdict(s) for c, s in result.items()}
    record["samples_read"] = len(parsed)
    text = with_vector(profiles_file.read_text(), profile, {c: s.median for c, s in result.items()})
    tmp = out.with_name(f".{out.name}.check.toml")
    try:  # the new file must load, and say what was derived, before it replaces anything
        atomic_write_bytes(tmp, text.encode())
        check_written(profiles, load_profiles(tmp), profile, result, profiles_file)
    finally:
        tmp.unlink(missing_ok=True)
    atomic_write_bytes(out, text.encode())
    atomic_write_bytes(prov, _json(record))
    for c in (c for c, s in result.items() if s.flagged):
        log(f"warning: the samples disagree on {c!r} (spread {result[c].spread:.2f})")
    return result


def check_written(
    before: dict, after: dict, profile: str, result: dict[str, ClassScore], source: Path
) -> None:
    """The profiles file as written, read back: ``profile``'s vector is the derived one
    (to its two decimals) and every other value of every profile is as it was, else one
    line (a table the text edit missed or moved would otherwise be "wrote ... use it")."""
    import numpy as np

    want = np.array([round(result[c].median, 2) for c in TERRAIN_NAMES], np.float32)
    problems = []
    if set(before) != set(after):
        problems.append(f"profiles {sorted(before)} became {sorted(after)}")
    elif not np.allclose(after[profile].traversability, want, atol=1e-6):
        problems.append(f"[profiles.{profile}.traversability] does not hold the derived vector")
    else:
        for name, old in before.items():
            new = after[name]
            same_vector = name == profile or np.array_equal(old.traversability, new.traversability)
            fields = [f for f in vars(old) if f != "traversability"]
            if not same_vector or any(getattr(old, f) != getattr(new, f) for f in fields):
                problems.append(f"[profiles.{name}] changed")
    if problems:
        raise CatvizError(
            f"{source}: the edited copy did not read back as intended ({'; '.join(problems)});"
            " nothing was written. Keep each [profiles.NAME.traversability] a plain table"
        )


def _json(record: dict) -> bytes:
    import json

    return (json.dumps(json_safe(record), indent=2) + "\n").encode()
