"""The question a vision-language model answers once per dataset and robot."""

from __future__ import annotations

import hashlib

from catviz.core.terrain import TERRAIN_DEFINITIONS, TERRAIN_NAMES


def build_prompt(profile: str, description: str, classes: tuple[str, ...] = TERRAIN_NAMES) -> str:
    """The text that goes with the sampled images: the robot, every class with its
    one-line definition, and the answer format (one JSON object, a score in [0, 1] per
    class)."""
    lines = [
        "The images were recorded by robots on the terrain a robot will have to drive.",
        f'The robot "{profile}": {description.strip()}',
        "",
        "For each terrain class below, score how well THIS robot can traverse it, from 0 "
        "(impossible or unsafe) to 1 (easy and safe). Judge the robot's abilities, not how "
        "common the class is in the images.",
        "",
        *[f"- {name}: {TERRAIN_DEFINITIONS[name]}" for name in classes],
        "",
        "Answer with one JSON object and nothing else, every class as a key and a number in "
        "[0, 1] as its value, for example:",
        "{" + ", ".join(f'"{name}": 0.5' for name in classes) + "}",
    ]
    return "\n".join(lines)


def prompt_hash(prompt: str) -> str:
    """sha256 of the prompt text, for the provenance record."""
    return hashlib.sha256(prompt.encode()).hexdigest()
