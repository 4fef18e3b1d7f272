"""The terrain class list: the C = 10 prompts of the model and the classes of catworld.

This is the one place that defines them. The segmenter's prompts, the traversability
vectors in ``model/profiles.toml`` (keyed by :attr:`TerrainClass.name`), catworld's
semantic ground truth and the viewer's class colours all follow this order.

Semantic ground truth has two more labels that are *not* terrain prompts: ``sky`` and
``person`` (a moving obstacle). The model never sees them as prompts; that is the point
of the pedestrian event in catworld.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class TerrainClass:
    """One semantic class: its id in label images, short name, text prompt and RGB colour."""

    id: int
    name: str
    prompt: str
    color: tuple[int, int, int]


TERRAIN_CLASSES: tuple[TerrainClass, ...] = (
    TerrainClass(0, "paved", "paved ground", (150, 150, 150)),
    TerrainClass(1, "dirt", "dirt trail", (150, 105, 60)),
    TerrainClass(2, "grass", "grass", (70, 160, 60)),
    TerrainClass(3, "gravel", "gravel", (190, 180, 150)),
    TerrainClass(4, "mud", "mud", (95, 70, 45)),
    TerrainClass(5, "stairs", "stairs", (230, 200, 50)),
    TerrainClass(6, "rocks", "rocks", (120, 110, 140)),
    TerrainClass(7, "bushes", "bushes", (30, 100, 40)),
    TerrainClass(8, "tree", "tree trunk", (100, 60, 30)),
    TerrainClass(9, "wall", "wall or building", (200, 80, 80)),
)

# Ground-truth-only labels (not prompts): their ids follow the terrain classes, so a new
# terrain class appended above moves them up instead of colliding with them (catworld
# recordings name every id in their metadata; re-render them after adding a class).
SKY = TerrainClass(len(TERRAIN_CLASSES), "sky", "sky", (135, 190, 235))
PERSON = TerrainClass(len(TERRAIN_CLASSES) + 1, "person", "person", (255, 0, 255))
GT_CLASSES: tuple[TerrainClass, ...] = (*TERRAIN_CLASSES, SKY, PERSON)

NUM_TERRAIN_CLASSES = len(TERRAIN_CLASSES)
TERRAIN_NAMES: tuple[str, ...] = tuple(c.name for c in TERRAIN_CLASSES)
TERRAIN_PROMPTS: tuple[str, ...] = tuple(c.prompt for c in TERRAIN_CLASSES)

# One line per class for a vision-language model deriving a robot's vector
# (catviz profiles derive): what the class covers, so that scores mean the same to it.
TERRAIN_DEFINITIONS: dict[str, str] = {
    "paved": "asphalt, concrete, paving stones or any sealed, flat, firm surface",
    "dirt": "bare packed earth or a dirt trail, firm when dry",
    "grass": "lawn or short meadow grass over firm ground",
    "gravel": "loose small stones on a path or verge",
    "mud": "wet, soft, sticky ground a wheel or foot sinks into",
    "stairs": "steps, stairs or a kerb: vertical rises of 10 cm or more",
    "rocks": "crossable stones and small boulders on uneven ground",
    "bushes": "low shrubs and dense vegetation a robot would have to push through",
    "tree": "a tree trunk: a solid obstacle",
    "wall": "a wall, building facade or other solid vertical structure",
}
assert tuple(TERRAIN_DEFINITIONS) == TERRAIN_NAMES, "one definition per terrain class"

# What depth geometry alone can say of a class (``catviz.geometry.ground``): a ground
# pixel (on the road plane) is one of the surfaces, an obstacle pixel (standing 0.6 m or
# more above it) one of the structures. stairs and rocks rise from the ground by a step
# that such a rule cannot tell from either side, so they belong to neither set.
GROUND_SURFACES: tuple[str, ...] = ("paved", "dirt", "grass", "gravel", "mud")
OBSTACLE_STRUCTURES: tuple[str, ...] = ("bushes", "tree", "wall")
GROUND_SURFACE_IDS: tuple[int, ...] = tuple(TERRAIN_NAMES.index(n) for n in GROUND_SURFACES)
OBSTACLE_STRUCTURE_IDS: tuple[int, ...] = tuple(TERRAIN_NAMES.index(n) for n in OBSTACLE_STRUCTURES)
