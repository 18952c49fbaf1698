"""The two view rules, one window at a time, in NumPy float64: the slow, obvious reference
that the batched torch path (``view_batch``) is tested against.

A rule maps (a window's world joints, the rig, the window's uniform draws) to a
``WindowView``: the camera-frame joints, the normalised 2D the model sees, the camera
and the placement. ``ViewRule`` says which rule and with what settings; ``views``
explains the rules. Placement and projection go through the pipeline's own functions
(``placement.apply_placement``, ``Camera.world_to_camera``, ``Camera.visible``,
``Camera.project``, ``lens.distort``), one candidate after the other.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..cameras import Camera, Rig, mirror_points, normalize_pixels
from ..cameras.lens import distort
from ..errors import ConfigError
from ..placement import Placement, apply_placement, yaw_matrix

#: the rules: "in_view" (the window placed inside the image), "authors" (their projection)
VIEW_RULES = ("in_view", "authors")
#: where the in_view rule may put the floor point (``placement.method`` of the pipeline)
FLOOR_RULES = ("region", "view")


@dataclass(frozen=True)
class ViewRule:
    """How a window's view is drawn (see ``views``).

    Parameters
    ----------
    rule : str, "in_view" or "authors"
    floor : str, in_view: "region" (floor points in the rig's region, the root path within
        root_slack_m of it) or "view" (floor points in the camera's field of view at root
        depths in root_depth_m)
    margin_px : float, px, what every joint keeps from the image border (in_view)
    near_m : float, m, least camera depth of every joint (in_view)
    root_slack_m : float, m, how far the root may leave the region (floor "region")
    root_depth_m : (float, float), m, every frame's root depth must lie in it (in_view)
    attempts : int, camera-and-yaw draws per window (in_view)
    candidates : int, floor points per attempt (in_view)
    coarse_frames : int, grid frames the candidates are screened on and the fallback is
        chosen by (in_view)
    """

    rule: str = "in_view"
    floor: str = "region"
    margin_px: float = 10.0
    near_m: float = 0.5
    root_slack_m: float = 1.0
    root_depth_m: tuple[float, float] = (3.0, 10.0)
    attempts: int = 32
    candidates: int = 8
    coarse_frames: int = 8

    def __post_init__(self) -> None:
        if self.rule not in VIEW_RULES:
            raise ConfigError(f"view_rule must be one of {', '.join(VIEW_RULES)}, got "
                              f"{self.rule!r}")
        if self.floor not in FLOOR_RULES:
            raise ConfigError(f"the in_view floor rule must be one of "
                              f"{', '.join(FLOOR_RULES)}, got {self.floor!r}")
        lo, hi = self.root_depth_m
        if not 0 < lo < hi:
            raise ConfigError(f"view root depth range must be 0 < min < max metres, got "
                              f"[{lo}, {hi}]")
        if min(self.attempts, self.candidates, self.coarse_frames) < 1:
            raise ConfigError("view attempts, candidates and coarse_frames must be >= 1")

    @property
    def streams_per_attempt(self) -> int:
        """Uniform draws per in_view attempt: camera, yaw, then 2 per floor point."""
        return 2 + 2 * self.candidates

    @property
    def streams(self) -> int:
        """Uniform draws per window."""
        return 1 if self.rule == "authors" else self.attempts * self.streams_per_attempt


@dataclass
class WindowView:
    """The view of one window of M frames and J joints.

    camera: index into the rig's cameras. yaw_rad, offset_m (3,): the placement (world
    +z turn, then floor translation; 0 for the authors rule). placed: False where the
    in_view rule found no placement (the fallback was used). joints_3d_camera: (M, J, 3)
    float64 m. pose_2d: (M, J, 2) float64, normalised 2D ``X / w * 2 - [1, h / w]``.
    """

    camera: int
    yaw_rad: float
    offset_m: np.ndarray
    placed: bool
    joints_3d_camera: np.ndarray
    pose_2d: np.ndarray


def spread(count: int, most: int) -> np.ndarray:
    """Up to `most` evenly spread indices of range(count), first and last included."""
    return np.unique(np.linspace(0, count - 1, min(count, most)).round().astype(np.int64))


def camera_of(rig: Rig, u: float) -> int:
    """The rig camera a uniform draw u in [0, 1) picks (uniformly)."""
    return min(int(u * len(rig.cameras)), len(rig.cameras) - 1)


# ------------------------------------------------------------------ authors


def authors_window(world_m: np.ndarray, rig: Rig, u: np.ndarray,
                   flip_perm: np.ndarray | None = None) -> WindowView:
    """The authors' view of one window: a rig camera drawn uniformly, the world joints
    projected as they are (no placement), ``x/z`` and ``y/z`` clamped to [-1, 1] before
    the lens, no test of depth, joints outside the image kept. A mirrored window
    (``flip_perm`` given) is the world window mirrored (left / right joints swapped,
    world x negated), projected through the same camera.

    Parameters
    ----------
    world_m : (M, J, 3) float, m, world joints (z-up)
    rig : Rig, the cameras drawn from
    u : (>= 1,) float64 in [0, 1), the window's draws (u[0] picks the camera)
    flip_perm : (J,) int or None, the joint set's left / right permutation: mirror first
    """
    world = np.asarray(world_m, dtype=np.float64)
    if flip_perm is not None:
        world = mirror_points(world, flip_perm)
    index = camera_of(rig, float(u[0]))
    camera = rig.cameras[index]
    cam3d = camera.world_to_camera(world)
    with np.errstate(divide="ignore", invalid="ignore"):
        x = np.clip(cam3d[..., 0] / cam3d[..., 2], -1.0, 1.0)
        y = np.clip(cam3d[..., 1] / cam3d[..., 2], -1.0, 1.0)
    xd, yd = distort(x, y, camera.k, camera.p, camera.opencv_model)
    px = np.stack([camera.fx * xd + camera.cx, camera.fy * yd + camera.cy], -1)
    return WindowView(index, 0.0, np.zeros(3), True, cam3d,
                      normalize_pixels(px, camera.width, camera.height))


# ------------------------------------------------------------------ in view


def in_view_window(world_m: np.ndarray, rig: Rig, u: np.ndarray, rule: ViewRule,
                   root: int) -> WindowView:
    """The in_view view of one window: attempt after attempt (a camera, a yaw), floor
    point after floor point, the first candidate whose placement keeps every joint of
    every frame visible (``Camera.visible``: in front of ``near_m``, inside the image
    with ``margin_px``, with and without the lens) and every frame's root depth in
    ``root_depth_m`` (floor rule "region": and the root path in the region) is taken.
    None: the candidate with the largest worst slack (``worst_slack``) is taken.

    Parameters
    ----------
    world_m : (M, J, 3) float, m, world joints (z-up, floor z ~ 0)
    rig : Rig; u : (rule.streams,) float64 in [0, 1), the window's draws
    rule : ViewRule; root : int, the root joint
    """
    world = np.asarray(world_m, dtype=np.float64)
    root_xy = world[:, root, :2]
    pivot = (root_xy.min(0) + root_xy.max(0)) / 2
    coarse = spread(len(world), rule.coarse_frames)
    best: tuple[float, WindowView] | None = None
    for attempt in np.split(np.asarray(u, dtype=np.float64), rule.attempts):
        index = camera_of(rig, float(attempt[0]))
        camera = rig.cameras[index]
        yaw = -math.pi + 2 * math.pi * float(attempt[1])
        turn = yaw_matrix(yaw)[:2, :2]
        draws = attempt[2:].reshape(rule.candidates, 2)
        if rule.floor == "region":
            targets, feasible = region_points(rig, rule, (root_xy - pivot) @ turn.T, draws)
        else:
            targets, feasible = view_points(camera, rule, draws), True
        for target in targets:
            offset = np.append(target - turn @ pivot, 0.0)
            placed = apply_placement(world, Placement(camera, yaw, offset, 0, len(world)))
            cam3d = camera.world_to_camera(placed)
            view = WindowView(index, yaw, offset, True, cam3d, np.empty(0))
            if feasible and _fits(camera, cam3d, rule, root):
                return _finish(camera, view)
            slack = worst_slack(camera, cam3d, coarse, rule, root)
            if best is None or slack > best[0]:
                best = (slack, view)
    assert best is not None
    best[1].placed = False
    return _finish(rig.cameras[best[1].camera], best[1])


def region_points(rig: Rig, rule: ViewRule, turned_root_xy: np.ndarray, draws: np.ndarray
                  ) -> tuple[np.ndarray, bool]:
    """Floor points (K, 2) m for the pivot, uniform in the box that keeps it in the rig's
    region and the turned root path (M, 2) (relative to the pivot) within root_slack_m of
    it, from draws (K, 2) in [0, 1); and whether that box exists (where it does not, the
    points lie between its crossed bounds: candidates for the fallback only)."""
    region, slack = rig.region, rule.root_slack_m
    lo = np.maximum(region.lo_m, region.lo_m - slack - turned_root_xy.min(0))
    hi = np.minimum(region.hi_m, region.hi_m + slack - turned_root_xy.max(0))
    return lo + draws * (hi - lo), bool((lo <= hi).all())


def view_points(camera: Camera, rule: ViewRule, draws: np.ndarray) -> np.ndarray:
    """Floor points (K, 2) m for the pivot: at a floor distance from the camera in the
    root depth range, within its horizontal field of view, from draws (K, 2) in [0, 1)."""
    centre, axis = camera.centre_m[:2], camera.axis_world[:2]
    heading = math.atan2(axis[1], axis[0])
    half_fov = math.atan2(camera.width / 2, camera.fx)
    near, far = rule.root_depth_m
    distance = near + (far - near) * draws[:, 0]
    angle = heading + half_fov * (2 * draws[:, 1] - 1)
    return centre + distance[:, None] * np.stack([np.cos(angle), np.sin(angle)], -1)


def _fits(camera: Camera, cam3d: np.ndarray, rule: ViewRule, root: int) -> bool:
    """Every joint visible and every frame's root depth in the range."""
    depth = cam3d[:, root, 2]
    lo, hi = rule.root_depth_m
    return bool(camera.visible(cam3d, rule.margin_px, rule.near_m).all()
                and depth.min() >= lo and depth.max() <= hi)


def worst_slack(camera: Camera, cam3d: np.ndarray, coarse: np.ndarray, rule: ViewRule,
                root: int) -> float:
    """How far a placement is from fitting, in metres (negative: by that much it does not):
    the least of, over the joints of the coarse frames, ``Z - near_m`` and the pinhole
    image bounds with the margin as ``X - x_lo Z``, ``x_hi Z - X`` (y alike; ``x_lo =
    (margin - cx) / fx``, ...), and over every frame's root, ``Z - min depth`` and ``max
    depth - Z``.

    Parameters
    ----------
    camera : Camera; cam3d : (M, J, 3) float64 m, the placed window in its frame
    coarse : (C,) int, the coarse frames; rule : ViewRule; root : int
    """
    p = cam3d[coarse].reshape(-1, 3)
    x, y, z = p[:, 0], p[:, 1], p[:, 2]
    m = rule.margin_px
    x_lo, x_hi = (m - camera.cx) / camera.fx, (camera.width - m - camera.cx) / camera.fx
    y_lo, y_hi = (m - camera.cy) / camera.fy, (camera.height - m - camera.cy) / camera.fy
    depth = cam3d[:, root, 2]
    lo, hi = rule.root_depth_m
    return float(min((z - rule.near_m).min(), (x - x_lo * z).min(), (x_hi * z - x).min(),
                     (y - y_lo * z).min(), (y_hi * z - y).min(), (depth - lo).min(),
                     (hi - depth).min()))


def _finish(camera: Camera, view: WindowView) -> WindowView:
    """The view with its normalised 2D (the camera's projection with the lens)."""
    view.pose_2d = normalize_pixels(camera.project(view.joints_3d_camera), camera.width,
                                    camera.height)
    return view
