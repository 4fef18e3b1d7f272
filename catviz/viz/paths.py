"""Entity paths: the one place that names them.

The pinhole camera sits at ``camera`` (a child of the root, like ``world``), so the 3D
view rooted at ``/`` shows its frustum moving with the robot, while 2D views rooted at
``camera`` show the image with its overlays.
"""

from __future__ import annotations

WORLD = "world"
WORLD_PATH_ALL = "world/trajectory/recorded"  # the whole recorded base path, static
WORLD_PATH_PAST = "world/trajectory/past"
WORLD_PATH_FUTURE = "world/trajectory/future"
WORLD_ROBOT = "world/robot"
WORLD_POINTS = "world/points"

CAMERA = "camera"
CAMERA_RGB = "camera/rgb"
CAMERA_DEPTH = "camera/depth"
CAMERA_TRAJECTORY = "camera/trajectory"
CAMERA_PATH_VISIBLE = "camera/trajectory/path_visible"
CAMERA_PATH_OCCLUDED = "camera/trajectory/path_occluded"
CAMERA_FOOTPRINT = "camera/trajectory/footprint"  # SegmentationImage: visible/occluded/buffer

GROUND_TRUTH = "ground_truth"
GT_SEMANTIC = "ground_truth/semantic"
GT_TRAVERSABLE = "ground_truth/traversable"  # + "/<profile>"

HEALTH_DEPTH_OFFSET = "health/sync/depth_offset_ms"
HEALTH_TF_OK = "health/tf/pose_ok"
HEALTH_VISIBLE_FRACTION = "health/trajectory/visible_fraction"
HEALTH_FUTURE_LENGTH = "health/trajectory/future_length_m"

LOG = "log"

TIMELINE_FRAME = "frame"
TIMELINE_TIME = "time"


def gt_traversable(profile: str) -> str:
    return f"{GT_TRAVERSABLE}/{profile}"


# ---- the model's outputs (issue: the CAT model in the replay)
SEMANTIC = "semantic"
SEMANTIC_CLASSES = "semantic/classes"  # SegmentationImage, argmax over the C prompts
SEMANTIC_PROBS = "semantic/probabilities"  # Tensor (N, N, C) at the model's resolution
PROFILES = "profiles"
COMPARE = "compare"
METRICS_TIMING = "metrics/timing"  # + "/<stage>_ms"
METRICS_PATH = "metrics/path"  # + "/<profile>/<metric>" (replay --metrics)


def path_metric(profile: str, metric: str) -> str:
    """Per-frame Path-vs-Rest metric of a profile's map against its buffered path."""
    return f"{METRICS_PATH}/{profile}/{metric}"


def profile_root(profile: str) -> str:
    """A profile's view: its own copy of the RGB image, its maps and its path on top."""
    return f"{PROFILES}/{profile}"


def profile_rgb(profile: str) -> str:
    return f"{profile_root(profile)}/rgb"


def profile_modulated(profile: str) -> str:
    return f"{profile_root(profile)}/modulated"


def profile_traversability(profile: str) -> str:
    return f"{profile_root(profile)}/traversability"


def profile_path(profile: str, occluded: bool) -> str:
    return f"{profile_root(profile)}/trajectory/path_{'occluded' if occluded else 'visible'}"


def profile_plan(profile: str) -> str:
    """A profile's pure-pursuit plan over its view: ``/arc``, ``/hazard`` (the arc's
    steps over ground its map masks) and ``/target``."""
    return f"{profile_root(profile)}/plan"


WORLD_PLAN = "world/plan"  # + "/<profile>/arc|target", the plans on the ground in 3D
HEALTH_PLAN = "health/plan"  # + "/<profile>/<series>" (replay --plan)


def world_plan(profile: str) -> str:
    return f"{WORLD_PLAN}/{profile}"


def plan_series(profile: str, series: str) -> str:
    """Per-frame plan health: hazard_share, hazard_length_m, target_distance_m."""
    return f"{HEALTH_PLAN}/{profile}/{series}"


def compare(a: str, b: str) -> str:
    return f"{COMPARE}/{a}_vs_{b}"


def compare_pairs(names: list[str]) -> list[tuple[str, str]]:
    """Pairs shown as differences: the first profile against each other one."""
    return [(names[0], other) for other in names[1:]]


# ---- labels (issue: trajectory-grounded labels with propagation health)
LABELS = "labels"
LABELS_RGB = "labels/rgb"
LABELS_TRAJECTORY = "labels/trajectory"  # the path the label was seeded from
LABELS_PROPOSAL = "labels/proposal"  # the machine's mask
LABELS_MASK = "labels/mask"  # the mask to train on (human when refined)
LABELS_GT = "labels/ground_truth"  # catworld: GT traversable mask of the labelled profile
HEALTH_CONFIDENCE = "health/labels/confidence"
HEALTH_CONFIDENCE_MIN = "health/labels/confidence_threshold"
HEALTH_IOU = "health/labels/temporal_iou"
HEALTH_IOU_MIN = "health/labels/iou_threshold"
HEALTH_FLAGGED = "health/labels/flagged"
HEALTH_GT_IOU = "health/labels/iou_vs_ground_truth"


# ---- closed-loop drives seen from above (catviz drive --rrd)
ROUTES = "routes"
ROUTES_TERRAIN = "routes/terrain"  # SegmentationImage of the scene's classes, top-down
ROUTES_GOAL = "routes/goal"


def route_entity(profile: str, what: str) -> str:
    """A profile's drive from above: ``untraversable`` (its ground truth), ``driven``
    (the base's path so far), ``plan`` (this step's plan), ``robot`` (where it is)."""
    return f"{ROUTES}/{profile}/{what}"
