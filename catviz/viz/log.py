"""Log frames and their projected trajectory to a Rerun recording stream.

Small functions named after what they log. Static data (camera intrinsics, annotation
contexts, the whole recorded path) is logged once; everything else once per frame after
one call that sets both timelines. Per-frame entities are logged on *every* frame, empty
when there is nothing to show, so that the viewer never shows a stale overlay.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np
import rerun as rr

from catviz.config import VizConfig
from catviz.core.errors import CatvizError
from catviz.core.terrain import TERRAIN_CLASSES
from catviz.core.topics import GT_SEMANTIC_TOPIC, GT_TRAVERSABLE_PREFIX
from catviz.geometry.camera import MM_PER_M, CameraModel, backproject_depth
from catviz.geometry.trajectory import ProjectedTrajectory
from catviz.geometry.transforms import transform_points
from catviz.io.frame import Frame
from catviz.pipeline import FrameResult, ModelMaps
from catviz.planner.pursuit import Plan
from catviz.scoring.overlap import mask_iou
from catviz.viz import colors, paths
from catviz.viz.colormaps import difference_rgb, traversability_rgb

PATH_RADIUS_PX = 2.0
PLAN_RADIUS_PX = 3.0
PLAN_TARGET_RADIUS_PX = 7.0
PLAN_DRAW_ORDER = 40.0  # plans over the paths
PLAN_SERIES = ("hazard_share", "hazard_length_m", "target_distance_m")
PATH_DRAW_ORDER = 30.0  # paths over every image
FOOTPRINT_OPACITY = 0.6
FOOTPRINT_DRAW_ORDER = 2.0


def _annotation(classes: tuple) -> rr.AnnotationContext:
    return rr.AnnotationContext([rr.AnnotationInfo(id=i, label=n, color=c) for i, n, c in classes])


def gt_entity(topic: str) -> str | None:
    """The entity of a ground-truth topic, or None for topics replay does not show."""
    if topic == GT_SEMANTIC_TOPIC:
        return paths.GT_SEMANTIC
    if topic.startswith(GT_TRAVERSABLE_PREFIX):
        return paths.gt_traversable(topic.removeprefix(GT_TRAVERSABLE_PREFIX))
    return None


def log_static(
    rec: rr.RecordingStream,
    camera: CameraModel,
    recorded_path: np.ndarray,
    ground_truth: bool,
    depth_max_m: float,
) -> None:
    """Once per recording: view coordinates, intrinsics, class colours, the whole path,
    and the styles of what is logged per frame."""
    rec.log(paths.WORLD, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    log_pinhole(rec, camera)
    rec.log(paths.CAMERA_FOOTPRINT, _annotation(colors.FOOTPRINT_CLASSES), static=True)
    if ground_truth:
        rec.log(paths.GT_SEMANTIC, _annotation(colors.SEMANTIC_CLASSES), static=True)
        rec.log(paths.GT_TRAVERSABLE, _annotation(colors.TRAVERSABLE_CLASSES), static=True)
    if len(recorded_path) > 1:
        rec.log(
            paths.WORLD_PATH_ALL,
            rr.LineStrips3D([recorded_path], colors=[colors.PATH_RECORDED], radii=[0.01]),
            static=True,
        )
    log_path_style(rec, paths.CAMERA_PATH_VISIBLE, paths.CAMERA_PATH_OCCLUDED)
    log_depth_style(rec, depth_max_m)
    rec.log(
        paths.CAMERA_FOOTPRINT,
        rr.SegmentationImage.from_fields(
            opacity=FOOTPRINT_OPACITY, draw_order=FOOTPRINT_DRAW_ORDER
        ),
        static=True,
    )
    rec.log(
        paths.WORLD_PATH_FUTURE,
        rr.LineStrips3D.from_fields(colors=[colors.PATH_FUTURE], radii=[0.03]),
        static=True,
    )
    rec.log(
        paths.WORLD_PATH_PAST,
        rr.LineStrips3D.from_fields(colors=[colors.PATH_PAST], radii=[0.02]),
        static=True,
    )
    for entity, name in (
        (paths.HEALTH_DEPTH_OFFSET, "depth - colour stamp (ms)"),
        (paths.HEALTH_TF_OK, "pose available (1/0)"),
        (paths.HEALTH_VISIBLE_FRACTION, "visible share of footprint"),
        (paths.HEALTH_FUTURE_LENGTH, "future path length (m)"),
    ):
        rec.log(entity, rr.SeriesLines(names=[name]), static=True)


def log_path_style(rec: rr.RecordingStream, visible_entity: str, occluded_entity: str) -> None:
    """Colours, width and draw order of a projected path, once (static): per frame only
    the strips are logged, which costs a fraction of the whole archetype."""
    for entity, color in (
        (visible_entity, colors.PATH_VISIBLE),
        (occluded_entity, colors.PATH_OCCLUDED),
    ):
        rec.log(
            entity,
            rr.LineStrips2D.from_fields(
                colors=[color], radii=[PATH_RADIUS_PX], draw_order=PATH_DRAW_ORDER
            ),
            static=True,
        )


DEPTH_RANGE_PERCENTILE = 90.0  # of the first frame's valid depth (the sky left out above it)
DEPTH_RANGE_STEP_M = 5.0  # the range ends on a whole multiple of this
DEPTH_RANGE_DEFAULT_M = 10.0  # without any depth to choose from


def depth_display_max_m(depth: np.ndarray | None, configured: float | None = None) -> float:
    """The top of the depth colour range (metres): ``configured`` when set, else the
    90th percentile of ``depth``'s valid pixels (the first frame's) rounded up to a whole
    5 m: 10 m for catworld, 50 m on a street, where a fixed 10 m turned everything red."""
    if configured is not None:
        return configured
    if depth is None:
        return DEPTH_RANGE_DEFAULT_M
    valid = depth[np.isfinite(depth) & (depth > 0)]
    if valid.size == 0:
        return DEPTH_RANGE_DEFAULT_M
    top = float(np.percentile(valid, DEPTH_RANGE_PERCENTILE))
    return max(DEPTH_RANGE_STEP_M, DEPTH_RANGE_STEP_M * math.ceil(top / DEPTH_RANGE_STEP_M))


def log_depth_style(rec: rr.RecordingStream, depth_max_m: float) -> None:
    """Depth is logged as millimetres, shown in metres over a fixed range (static)."""
    rec.log(
        paths.CAMERA_DEPTH,
        rr.DepthImage.from_fields(
            meter=MM_PER_M, depth_range=(0.0, depth_max_m * MM_PER_M), colormap="turbo"
        ),
        static=True,
    )


def log_pinhole(rec: rr.RecordingStream, camera: CameraModel) -> None:
    """Intrinsics of the camera entity (static: they do not change during a recording)."""
    rec.log(
        paths.CAMERA,
        rr.Pinhole(
            image_from_camera=camera.K,
            resolution=[camera.width, camera.height],
            camera_xyz=rr.ViewCoordinates.RDF,
            image_plane_distance=1.0,
        ),
        static=True,
    )


def set_frame_time(rec: rr.RecordingStream, frame: Frame) -> None:
    """The one time setter per frame: both timelines."""
    rec.set_time(paths.TIMELINE_FRAME, sequence=frame.number)
    rec.set_time(paths.TIMELINE_TIME, timestamp=np.datetime64(frame.stamp_ns, "ns"))


@dataclass
class ScalarColumns:
    """Per-frame scalars held back and sent as one column per entity (``send``), instead
    of one log call per value: for a file sink, where nobody watches the plots grow, this
    takes most of the per-frame cost of the time series away."""

    rows: dict[str, list[tuple[int, int, float]]] = field(default_factory=dict)

    def add(self, entity: str, frame: Frame, value: float) -> None:
        self.rows.setdefault(entity, []).append((frame.number, frame.stamp_ns, float(value)))

    def send(self, rec: rr.RecordingStream) -> None:
        for entity, rows in self.rows.items():
            index, stamp, value = zip(*rows, strict=True)
            rec.send_columns(
                entity,
                indexes=[
                    rr.TimeColumn(paths.TIMELINE_FRAME, sequence=index),
                    rr.TimeColumn(
                        paths.TIMELINE_TIME, timestamp=np.array(stamp, dtype="datetime64[ns]")
                    ),
                ],
                columns=rr.Scalars.columns(scalars=value),
            )
        self.rows.clear()


def log_scalar(
    rec: rr.RecordingStream, entity: str, frame: Frame, value: float, columns: ScalarColumns | None
) -> None:
    """One time-series value now, or held back in ``columns`` (sent by the caller)."""
    if columns is None:
        rec.log(entity, rr.Scalars(value))
    else:
        columns.add(entity, frame, value)


def log_camera_pose(rec: rr.RecordingStream, frame: Frame) -> None:
    T = frame.T_world_cam
    if T is not None:
        rec.log(paths.CAMERA, rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3]))


def rgb_archetype(frame: Frame, jpeg_quality: int) -> rr.EncodedImage | rr.Image:
    """The colour image as JPEG: recorded JPEG bytes pass through without re-encoding."""
    jpeg = frame.jpeg_bytes
    if jpeg is not None:
        return rr.EncodedImage(contents=jpeg, media_type="image/jpeg")
    return rr.Image(frame.rgb).compress(jpeg_quality=jpeg_quality)


def log_rgb(rec: rr.RecordingStream, frame: Frame, image: rr.EncodedImage | rr.Image) -> None:
    rec.log(paths.CAMERA_RGB, image)


def log_depth(rec: rr.RecordingStream, frame: Frame) -> None:
    """Depth as 16-bit millimetres (half the bytes of float32), shown in metres, fixed range."""
    if not frame.has_depth:
        return
    mm = frame.depth_mm
    if mm is None:
        depth = frame.depth
        if depth is None:  # has_depth: depth_m or depth_mm is set
            raise CatvizError(f"frame {frame.number}: has_depth but no depth")
        mm = np.nan_to_num(depth * MM_PER_M, nan=0.0, posinf=0.0)
        mm = np.clip(mm, 0, 65535).astype(np.uint16)
    rec.log(paths.CAMERA_DEPTH, rr.DepthImage(mm))  # meter, range, colormap: static


def _runs(points: np.ndarray, flags: np.ndarray, want: bool) -> list[np.ndarray]:
    """Contiguous runs of points whose flag equals ``want`` (at least two points each)."""
    selected = np.asarray(flags, bool) == want
    if not selected.any():
        return []
    # Run boundaries: where the selection switches on or off.
    edges = np.flatnonzero(np.diff(np.r_[False, selected, False].astype(np.int8)))
    return [points[a:b] for a, b in zip(edges[::2], edges[1::2], strict=True) if b - a > 1]


def log_projected_path(
    rec: rr.RecordingStream,
    traj: ProjectedTrajectory | None,
    visible_entity: str = paths.CAMERA_PATH_VISIBLE,
    occluded_entity: str = paths.CAMERA_PATH_OCCLUDED,
) -> None:
    """Centre line on the image: visible and occluded runs in their own colours."""
    if traj is None:
        visible: list[np.ndarray] = []
        occluded: list[np.ndarray] = []
    else:
        visible = _runs(traj.path_px, traj.path_occluded, False)
        occluded = _runs(traj.path_px, traj.path_occluded, True)
    # the style is static (log_path_style)
    rec.log(visible_entity, rr.LineStrips2D(visible))
    rec.log(occluded_entity, rr.LineStrips2D(occluded))


def footprint_image(traj: ProjectedTrajectory) -> np.ndarray:
    """Class-id image of the footprint layers (ids in colors.FOOTPRINT_CLASSES)."""
    # Layers by rising id, combined with a max: whole-image arithmetic on uint8 views is
    # several times faster than boolean-mask assignment.
    seg = traj.buffered.view(np.uint8) * np.uint8(colors.FOOTPRINT_ID_BUFFER)
    np.maximum(seg, traj.ribbon.view(np.uint8) * np.uint8(colors.FOOTPRINT_ID_VISIBLE), out=seg)
    np.maximum(
        seg, traj.ribbon_occluded.view(np.uint8) * np.uint8(colors.FOOTPRINT_ID_OCCLUDED), out=seg
    )
    return seg


def log_footprint(rec: rr.RecordingStream, frame: Frame, traj: ProjectedTrajectory | None) -> None:
    seg = (
        footprint_image(traj)
        if traj is not None
        else np.zeros((frame.height, frame.width), np.uint8)
    )
    rec.log(paths.CAMERA_FOOTPRINT, rr.SegmentationImage(seg))  # style: static


def log_trajectory_3d(
    rec: rr.RecordingStream, frame: Frame, past: np.ndarray, traj: ProjectedTrajectory | None
) -> None:
    """Future ground path, the past trail and the robot's position in the 3D view."""
    future = [] if traj is None or len(traj.ground_world) < 2 else [traj.ground_world]
    rec.log(paths.WORLD_PATH_FUTURE, rr.LineStrips3D(future))  # style: static
    rec.log(paths.WORLD_PATH_PAST, rr.LineStrips3D([past] if len(past) > 1 else []))
    if frame.T_world_base is not None:
        T = frame.T_world_base
        rec.log(paths.WORLD_ROBOT, rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3]))


def log_health(
    rec: rr.RecordingStream,
    frame: Frame,
    traj: ProjectedTrajectory | None,
    columns: ScalarColumns | None = None,
) -> None:
    """Sync offset, TF status and trajectory visibility as time series."""
    if frame.depth_offset_s is not None:
        log_scalar(rec, paths.HEALTH_DEPTH_OFFSET, frame, frame.depth_offset_s * 1e3, columns)
    log_scalar(rec, paths.HEALTH_TF_OK, frame, float(frame.T_world_base is not None), columns)
    if traj is not None:
        log_scalar(rec, paths.HEALTH_VISIBLE_FRACTION, frame, traj.visible_fraction, columns)
        g = traj.ground_world
        length = float(np.linalg.norm(np.diff(g, axis=0), axis=1).sum()) if len(g) > 1 else 0.0
        log_scalar(rec, paths.HEALTH_FUTURE_LENGTH, frame, length, columns)


def log_warnings(rec: rr.RecordingStream, frame: Frame) -> None:
    for kind, message in frame.warnings:
        rec.log(
            paths.LOG,
            rr.TextLog(f"frame {frame.number}: {kind}: {message}", level=rr.TextLogLevel.WARN),
        )


def log_ground_truth(rec: rr.RecordingStream, frame: Frame) -> None:
    """catworld's ground truth: semantic class ids and per-profile traversable masks."""
    for topic, image in frame.ground_truth.items():
        entity = gt_entity(topic)
        if entity is None:
            continue
        if entity != paths.GT_SEMANTIC:
            image = (image > 0).astype(np.uint8)  # 0/255 in the bag → class ids 0/1
        rec.log(entity, rr.SegmentationImage(image))


def log_points(rec: rr.RecordingStream, frame: Frame, config: VizConfig) -> None:
    """A depth point cloud coloured by the RGB image, in the world frame (opt-in: costly);
    points beyond the depth colour range are left out."""
    T = frame.T_world_cam
    if frame.depth is None or T is None:
        return
    pts, pix = backproject_depth(frame.camera, frame.depth, config.points_stride)
    near = pts[:, 2] <= (config.depth_max_m or DEPTH_RANGE_DEFAULT_M)
    pts, pix = pts[near], pix[near]
    rgb = frame.rgb[pix[:, 0], pix[:, 1]]
    rec.log(paths.WORLD_POINTS, rr.Points3D(transform_points(T, pts), colors=rgb, radii=[0.01]))


MAP_JPEG_QUALITY = 90
MAP_OPACITY = 0.65
MAP_DRAW_ORDER = 10.0  # the traversability map over the profile's RGB


def jpeg_image(rgb: np.ndarray, quality: int = MAP_JPEG_QUALITY) -> rr.EncodedImage:
    """An RGB uint8 image as JPEG; opacity and draw order are logged once, static
    (:func:`log_model_static`)."""
    ok, buf = cv2.imencode(
        ".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, quality]
    )
    assert ok, "OpenCV failed to encode a JPEG"
    return rr.EncodedImage(contents=buf.tobytes(), media_type="image/jpeg")


def log_semantic(rec: rr.RecordingStream, maps: ModelMaps) -> None:
    """Argmax class map (named and coloured by the annotation context) and probabilities."""
    rec.log(paths.SEMANTIC_CLASSES, rr.SegmentationImage(maps.semantic_classes))
    # As uint8 (probability x 255): a quarter of the float32 bytes, ample for viewing.
    probs = np.round(maps.semantic_probs * 255).astype(np.uint8)
    rec.log(paths.SEMANTIC_PROBS, rr.Tensor(probs, dim_names=("height", "width", "class")))


def log_profile(
    rec: rr.RecordingStream,
    name: str,
    maps: ModelMaps,
    image: rr.EncodedImage | rr.Image,
    traj: ProjectedTrajectory | None,
) -> None:
    """One profile's view: the RGB, its traversability over it, its modulated map, its path."""
    rec.log(paths.profile_rgb(name), image)
    rec.log(
        paths.profile_traversability(name),  # opacity, draw order: log_model_static
        jpeg_image(traversability_rgb(maps.traversability[name])),
    )
    rec.log(paths.profile_modulated(name), jpeg_image(traversability_rgb(maps.suitability[name])))
    log_projected_path(rec, traj, paths.profile_path(name, False), paths.profile_path(name, True))


def log_compare(rec: rr.RecordingStream, a: str, b: str, maps: ModelMaps) -> None:
    """Display-space difference (T_a - T_b) / 2 on a diverging map centred on 0."""
    diff = maps.traversability[a] - maps.traversability[b]
    rec.log(paths.compare(a, b), jpeg_image(difference_rgb(diff)))


def plan_strips(plan: Plan) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """The arc's image polyline split into (clear, hazard) runs: a step belongs to the
    hazard runs when it crosses ground the map masks; steps with an end out of view are
    left out."""
    px, crossing = plan.arc_px, plan.arc_crossing
    ok = np.isfinite(px).all(axis=1)
    clear: list[np.ndarray] = []
    hazard: list[np.ndarray] = []
    start = None
    for i in range(len(px) - 1):
        kind = None if not (ok[i] and ok[i + 1]) else bool(crossing[i])
        if start is not None and kind != start[1]:
            (hazard if start[1] else clear).append(px[start[0] : i + 1])
            start = None
        if start is None and kind is not None:
            start = (i, kind)
    if start is not None:
        (hazard if start[1] else clear).append(px[start[0] :])
    return clear, hazard


def log_plan(
    rec: rr.RecordingStream,
    frame: Frame,
    name: str,
    plan: Plan | None,
    columns: ScalarColumns | None = None,
) -> None:
    """One profile's plan: the arc (green, red where it crosses masked ground) and its
    target over the profile's view, both on the ground in 3D, and its health series.
    ``plan`` None (no camera pose this frame) logs them empty."""
    root, world = paths.profile_plan(name), paths.world_plan(name)
    clear, hazard = plan_strips(plan) if plan is not None else ([], [])
    rec.log(f"{root}/arc", rr.LineStrips2D(clear))  # styles: log_plan_static
    rec.log(f"{root}/hazard", rr.LineStrips2D(hazard))
    target_px = plan.target_px if plan is not None else None
    rec.log(f"{root}/target", rr.Points2D([target_px] if target_px is not None else []))
    arc_world: list[np.ndarray] = []
    target_world: list[np.ndarray] = []
    if plan is not None and target_px is not None and frame.T_world_base is not None:
        target_base = plan.target_base
        if target_base is None:  # plan_on_map sets target_px and target_base together
            raise CatvizError(f"plan of {name!r}: a target pixel without its ground point")
        ground = plan.arc_base[:, :3, 3].copy()
        ground[:, 2] = target_base[2]
        arc_world = [transform_points(frame.T_world_base, ground)]
        target_world = [transform_points(frame.T_world_base, target_base[None])[0]]
    rec.log(f"{world}/arc", rr.LineStrips3D(arc_world))
    rec.log(f"{world}/target", rr.Points3D(target_world))
    if plan is None:
        return
    values = (plan.hazard_share, plan.hazard_length_m, plan.target_distance_m)
    for series, value in zip(PLAN_SERIES, values, strict=True):
        if np.isfinite(value):
            log_scalar(rec, paths.plan_series(name, series), frame, value, columns)


def log_plan_static(rec: rr.RecordingStream, profiles: list[str] | tuple[str, ...]) -> None:
    """Colours, widths and draw order of every profile's plan, and its series names."""
    for name in profiles:
        root, world = paths.profile_plan(name), paths.world_plan(name)
        for entity, color in (
            (f"{root}/arc", colors.PLAN_ARC),
            (f"{root}/hazard", colors.PLAN_HAZARD),
        ):
            rec.log(
                entity,
                rr.LineStrips2D.from_fields(
                    colors=[color], radii=[PLAN_RADIUS_PX], draw_order=PLAN_DRAW_ORDER
                ),
                static=True,
            )
        rec.log(
            f"{root}/target",
            rr.Points2D.from_fields(
                colors=[colors.PLAN_TARGET],
                radii=[PLAN_TARGET_RADIUS_PX],
                draw_order=PLAN_DRAW_ORDER + 1,
            ),
            static=True,
        )
        rec.log(f"{world}/arc", rr.LineStrips3D.from_fields(colors=[colors.PLAN_ARC]), static=True)
        rec.log(
            f"{world}/target",
            rr.Points3D.from_fields(colors=[colors.PLAN_TARGET], radii=[0.15]),
            static=True,
        )
        for series in PLAN_SERIES:
            rec.log(
                paths.plan_series(name, series),
                rr.SeriesLines(names=[f"{name}: {series.replace('_', ' ')}"]),
                static=True,
            )


def log_model(
    rec: rr.RecordingStream,
    result: FrameResult,
    image: rr.EncodedImage | rr.Image,
    columns: ScalarColumns | None = None,
    planning: bool = False,
) -> None:
    """Every model output of one frame: semantics, each profile, each pair, stage timings,
    and with ``planning`` each profile's plan."""
    maps = result.maps
    if maps is None:
        return
    log_semantic(rec, maps)
    names = list(maps.traversability)
    for name in names:
        log_profile(rec, name, maps, image, result.profile_trajectories.get(name))
    for a, b in paths.compare_pairs(names):
        log_compare(rec, a, b, maps)
    if planning:
        for name in names:
            log_plan(rec, result.frame, name, result.plans.get(name), columns)
    for stage, ms in maps.timings_ms.items():
        log_scalar(rec, f"{paths.METRICS_TIMING}/{stage}_ms", result.frame, ms, columns)


def log_model_static(
    rec: rr.RecordingStream,
    class_names: tuple[str, ...],
    profiles: list[str] | tuple[str, ...],
    image_size: tuple[int, int],
    map_size: int,
) -> None:
    """Names and colours of the C prompt classes for the semantic map; for every map, the
    scale that lays its ``map_size`` square over the ``image_size`` (W, H) camera image
    and its filtering; each profile's map opacity and path style."""
    scale = rr.Transform3D(scale=[image_size[0] / map_size, image_size[1] / map_size, 1.0])
    smooth = rr.EncodedImage.from_fields(magnification_filter="Linear")
    rec.log(paths.SEMANTIC_CLASSES, scale, static=True)
    for name in profiles:
        for entity in (paths.profile_traversability(name), paths.profile_modulated(name)):
            rec.log(entity, scale, smooth, static=True)
        rec.log(
            paths.profile_traversability(name),
            rr.EncodedImage.from_fields(opacity=MAP_OPACITY, draw_order=MAP_DRAW_ORDER),
            static=True,
        )
        log_path_style(rec, paths.profile_path(name, False), paths.profile_path(name, True))
    for a, b in paths.compare_pairs(list(profiles)):
        rec.log(paths.compare(a, b), scale, smooth, static=True)
    by_name = {c.name: c for c in TERRAIN_CLASSES}
    infos = []
    for i, name in enumerate(class_names):
        c = by_name.get(name)
        color = (*c.color, 255) if c is not None else (128, 128, 128, 255)
        infos.append(rr.AnnotationInfo(id=i, label=name, color=color))
    rec.log(paths.SEMANTIC_CLASSES, rr.AnnotationContext(infos), static=True)


def log_frame(
    rec: rr.RecordingStream,
    result: FrameResult,
    past: np.ndarray,
    config: VizConfig,
    columns: ScalarColumns | None = None,
    planning: bool = False,
) -> None:
    """Everything replay shows for one frame; ``past`` is the trail (N, 3) in the world.

    ``columns``: hold the time series back for sending in batches (file sinks);
    ``planning``: the profiles' plans too (replay --plan)."""
    frame, traj = result.frame, result.trajectory
    set_frame_time(rec, frame)
    log_camera_pose(rec, frame)
    image = rgb_archetype(frame, config.jpeg_quality)
    log_rgb(rec, frame, image)
    log_model(rec, result, image, columns, planning)
    log_depth(rec, frame)
    log_projected_path(rec, traj)
    log_footprint(rec, frame, traj)
    log_trajectory_3d(rec, frame, past, traj)
    log_health(rec, frame, traj, columns)
    log_ground_truth(rec, frame)
    log_warnings(rec, frame)
    if config.points:
        log_points(rec, frame, config)


# ---------------------------------------------------------------------------- labels


def log_labels_static(rec: rr.RecordingStream, min_confidence: float, min_iou: float) -> None:
    """Mask colours, the path style and the series styles of the label health plots."""
    log_path_style(
        rec, f"{paths.LABELS_TRAJECTORY}/path_visible", f"{paths.LABELS_TRAJECTORY}/path_occluded"
    )
    rec.log(paths.LABELS_MASK, _annotation(colors.LABEL_CLASSES), static=True)
    rec.log(paths.LABELS_PROPOSAL, _annotation(colors.PROPOSAL_CLASSES), static=True)
    rec.log(paths.LABELS_GT, _annotation(colors.GT_LABEL_CLASSES), static=True)
    for entity, name in (
        (paths.HEALTH_CONFIDENCE, "confidence"),
        (paths.HEALTH_CONFIDENCE_MIN, f"confidence threshold ({min_confidence:g})"),
        (paths.HEALTH_IOU, "IoU with the propagated previous mask"),
        (paths.HEALTH_IOU_MIN, f"IoU threshold ({min_iou:g})"),
        (paths.HEALTH_FLAGGED, "flagged for review (1/0)"),
        (paths.HEALTH_GT_IOU, "label IoU against ground truth"),
    ):
        rec.log(entity, rr.SeriesLines(names=[name]), static=True)


def log_labels(
    rec: rr.RecordingStream,
    frame: Frame,
    image: rr.EncodedImage | rr.Image,
    labels,
    traj: ProjectedTrajectory | None,
    gt_mask: np.ndarray | None,
    min_confidence: float,
    min_iou: float,
) -> float | None:
    """One frame's label decision: masks over the RGB, health series, a warning if flagged.

    ``labels`` is a :class:`catviz.labels.storage.FrameLabels` or None (frame not labelled).
    Returns the label's IoU against ``gt_mask`` when both exist.
    """
    rec.log(paths.LABELS_RGB, image)
    log_projected_path(
        rec,
        traj,
        f"{paths.LABELS_TRAJECTORY}/path_visible",
        f"{paths.LABELS_TRAJECTORY}/path_occluded",
    )
    rec.log(paths.HEALTH_CONFIDENCE_MIN, rr.Scalars(min_confidence))
    rec.log(paths.HEALTH_IOU_MIN, rr.Scalars(min_iou))
    if gt_mask is not None:
        rec.log(paths.LABELS_GT, rr.SegmentationImage(gt_mask.astype(np.uint8)))
    if labels is None:
        rec.log(
            paths.LOG,
            rr.TextLog(
                f"frame {frame.number}: no label for this frame", level=rr.TextLogLevel.WARN
            ),
        )
        return None
    mask = labels.mask
    rec.log(paths.LABELS_MASK, rr.SegmentationImage(mask.astype(np.uint8), draw_order=5.0))
    rec.log(
        paths.LABELS_PROPOSAL,
        rr.SegmentationImage(labels.proposal.astype(np.uint8), draw_order=4.0),
    )
    if labels.confidence is not None:
        rec.log(paths.HEALTH_CONFIDENCE, rr.Scalars(labels.confidence))
    if labels.iou is not None:
        rec.log(paths.HEALTH_IOU, rr.Scalars(labels.iou))
    rec.log(paths.HEALTH_FLAGGED, rr.Scalars(float(labels.flagged)))
    if labels.flagged:
        rec.log(
            paths.LOG,
            rr.TextLog(
                f"frame {frame.number}: label flagged for review: {labels.reason} "
                f"({labels.provenance})",
                level=rr.TextLogLevel.WARN,
            ),
        )
    if gt_mask is None or gt_mask.shape != mask.shape:
        return None
    iou = mask_iou(mask, gt_mask, empty=1.0)
    rec.log(paths.HEALTH_GT_IOU, rr.Scalars(iou))
    return iou
