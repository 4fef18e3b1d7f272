"""Fixed colours (RGBA) of everything catviz draws; never chosen per frame."""

from __future__ import annotations

from catviz.core.terrain import GT_CLASSES

PATH_VISIBLE = (40, 220, 255, 255)  # cyan: the future path where the camera sees the ground
PATH_OCCLUDED = (255, 60, 200, 255)  # magenta: hidden behind something nearer
FOOTPRINT_VISIBLE = (40, 220, 255, 110)
FOOTPRINT_OCCLUDED = (255, 60, 200, 140)
FOOTPRINT_BUFFER = (255, 220, 40, 70)  # safety margin around the footprint
PATH_RECORDED = (150, 150, 150, 255)
PATH_PAST = (255, 170, 40, 255)
PATH_FUTURE = (40, 220, 255, 255)
PLAN_ARC = (120, 255, 80, 255)  # green: the planned arc over ground the map calls traversable
PLAN_HAZARD = (255, 30, 30, 255)  # red: its steps over ground the map masks (the hazard)
PLAN_TARGET = (255, 240, 0, 255)  # yellow: the furthest reachable point it steers to

# Class ids of the footprint SegmentationImage.
FOOTPRINT_NONE, FOOTPRINT_ID_BUFFER, FOOTPRINT_ID_VISIBLE, FOOTPRINT_ID_OCCLUDED = 0, 1, 2, 3
FOOTPRINT_CLASSES = (
    # Id 0 must be listed as transparent: Rerun gives unlisted ids a colour of its own.
    (FOOTPRINT_NONE, "none", (0, 0, 0, 0)),
    (FOOTPRINT_ID_BUFFER, "safety buffer", FOOTPRINT_BUFFER),
    (FOOTPRINT_ID_VISIBLE, "footprint (visible)", FOOTPRINT_VISIBLE),
    (FOOTPRINT_ID_OCCLUDED, "footprint (occluded)", FOOTPRINT_OCCLUDED),
)

# Ground-truth traversable masks: 0 untraversable, 1 traversable.
TRAVERSABLE_CLASSES = (
    (0, "untraversable", (220, 50, 40, 90)),
    (1, "traversable", (40, 90, 230, 110)),
)

SEMANTIC_CLASSES = tuple((c.id, c.name, (*c.color, 255)) for c in GT_CLASSES)

# Label masks (SegmentationImage ids): 0 transparent, 1 the mask.
LABEL_CLASSES = ((0, "none", (0, 0, 0, 0)), (1, "label", (40, 230, 120, 120)))
PROPOSAL_CLASSES = ((0, "none", (0, 0, 0, 0)), (1, "proposal", (255, 170, 40, 110)))
GT_LABEL_CLASSES = ((0, "none", (0, 0, 0, 0)), (1, "ground truth", (40, 90, 230, 150)))

# Closed-loop drives from above (catviz drive --rrd): one colour per profile, in order.
ROUTE_PALETTE = (
    (255, 140, 0, 255),  # orange
    (0, 200, 255, 255),  # cyan
    (230, 60, 200, 255),  # magenta
    (120, 230, 60, 255),  # green
)
ROUTE_GOAL = (255, 240, 0, 255)
