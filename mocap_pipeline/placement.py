"""Where the subject stands in each virtual view.

A view places one clip of a sequence (world joints, z-up, metres, floor z ~ 0) in front of
one camera of a rig by a rigid motion on the floor:

    X' = Rz(yaw) @ X + offset,   offset = (ox, oy, 0) metres

which is the same as turning the clip about the vertical line through its root
trajectory's centre (the centre of the root's x-y bounding box) by ``yaw`` and then moving
that centre to a floor point sampled inside the rig's region. A placement is accepted when
every joint of every frame is more than ``near_m`` in front of the camera and projects,
both without and with lens distortion, inside the image with ``margin_px`` to spare.

Two rules say where the clip may stand (``placement.method``):

- ``region`` (the default): the root's trajectory centre is in the rig's floor region and
  the root within ``root_slack_m`` of it. Sequences too large for the rig (a 20 m walk)
  are cut into clips (contiguous frame ranges): first greedily, so that each clip's root
  path fits in a square of the allowed area's shorter side (any yaw then fits), then by
  halving clips that still cannot be placed, never below ``min_clip_frames``.
- ``view``: the root may leave the region; what must hold is the visibility above and a
  root depth in [``min_root_depth_m``, ``max_root_depth_m``]. For a camera and a yaw the
  floor offsets that satisfy it form a convex polygon (``view_offsets``), so whether a
  clip fits is decided exactly (pinhole; distortion is checked after) over a grid of
  yaws that includes the two that run the path's main direction along the camera's
  viewing direction. Each clip is the longest that fits from where the previous one
  ended (found by bisection); a tail shorter than ``min_clip_frames`` becomes a clip of
  that length overlapping the previous one. Each clip is placed on its own: a yaw drawn
  among the grid's fitting ones, the offset drawn uniformly from its polygon.

Frames of clips that cannot be placed are dropped and counted.
"""

from __future__ import annotations

import functools
import math
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .cameras import Camera, Rig
from .config import PlacementConfig
from .view_offsets import (
    CLEAR_M,
    FITS,
    UNDECIDED,
    CameraTables,
    ViewBounds,
    camera_tables,
    depth_feasible,
    half_planes,
    inradius_bounds,
    polygon,
    sample,
)

#: Failure causes counted per attempt (see PlacementResult.failures).
FAIL_REGION = "trajectory larger than the region at this yaw"
FAIL_VIEW = "no sampled floor point keeps the body in the image"
FAIL_FULL = "some frame leaves the image or crosses the near plane"


@dataclass
class Placement:
    """One view of one clip.

    camera: the rig camera. yaw_rad: turn about world +z (counter-clockwise seen from
    above). offset_m: (3,) translation after the turn, z = 0. frame_start, frame_stop: the
    clip is frames [frame_start, frame_stop) of the sequence. attempts: tries it took.
    """

    camera: Camera
    yaw_rad: float
    offset_m: np.ndarray
    frame_start: int
    frame_stop: int
    attempts: int = 1

    def __post_init__(self) -> None:
        self.offset_m = np.array(self.offset_m, dtype=np.float64).reshape(3)
        self.yaw_rad = float(self.yaw_rad)
        self.frame_start, self.frame_stop = int(self.frame_start), int(self.frame_stop)
        if not 0 <= self.frame_start < self.frame_stop:
            raise ValueError(f"placement frames [{self.frame_start}, {self.frame_stop}) "
                             "must be a non-empty range")

    @property
    def camera_name(self) -> str:
        return self.camera.name

    @property
    def num_frames(self) -> int:
        return self.frame_stop - self.frame_start

    def to_dict(self) -> dict[str, Any]:
        """Plain numbers and lists (JSON/YAML/Parquet metadata friendly)."""
        return {"camera_name": self.camera_name, "yaw_rad": self.yaw_rad,
                "offset_m": self.offset_m.tolist(), "frame_start": self.frame_start,
                "frame_stop": self.frame_stop, "attempts": self.attempts}

    @classmethod
    def from_dict(cls, data: dict[str, Any], rig: Rig) -> Placement:
        """Inverse of ``to_dict``; the camera is looked up by name in `rig`."""
        values = dict(data)
        return cls(rig.camera(values.pop("camera_name")), **values)


@dataclass
class Projection:
    """One placed view as the exact check computed it, in the corpus's float32:
    joints_3d_camera (n, J, 3) metres and joints_2d (n, J, 2) pixels with distortion,
    bit for bit ``projection.project_view`` of its placement, cast to float32."""

    joints_3d_camera: np.ndarray
    joints_2d: np.ndarray


@dataclass
class PlacementResult:
    """All views of one sequence.

    placements: ordered by frame_start, then view. skipped_reason: None when at least one
    view was placed, else a one-line reason. clips: the frame ranges that got views.
    dropped_frames: frames in no placed clip. failed_views: views (after a clip's first)
    that found no placement. failures: attempt failures counted by cause. projections:
    each placement's Projection (same order).
    """

    placements: list[Placement]
    skipped_reason: str | None = None
    clips: list[tuple[int, int]] = field(default_factory=list)
    dropped_frames: int = 0
    failed_views: int = 0
    failures: dict[str, int] = field(default_factory=dict)
    projections: list[Projection] = field(default_factory=list)


def yaw_matrix(yaw_rad: float) -> np.ndarray:
    """(3, 3) rotation about world +z by yaw_rad (counter-clockwise seen from above)."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def apply_placement(joints_world_m: np.ndarray, placement: Placement) -> np.ndarray:
    """Place a clip: full sequence (T, J, 3) world metres -> clip (stop - start, J, 3).

    ``X' = Rz(yaw) X + offset`` on frames [frame_start, frame_stop); reproduces exactly
    what ``place_sequence`` checked.
    """
    joints = np.asarray(joints_world_m, dtype=np.float64)
    if joints.ndim != 3 or joints.shape[-1] != 3:
        raise ValueError(f"joints_world_m must be (T, J, 3), got {joints.shape}")
    if placement.frame_stop > joints.shape[0]:
        raise ValueError(f"placement frames [{placement.frame_start}, {placement.frame_stop}) "
                         f"beyond a sequence of {joints.shape[0]} frames")
    clip = joints[placement.frame_start:placement.frame_stop]
    return clip @ yaw_matrix(placement.yaw_rad).T + placement.offset_m


def joints_visible(joints_world_m: np.ndarray, camera: Camera, margin_px: float,
                   near_m: float) -> bool:
    """True when every point (..., 3) (world metres) is visible (see ``Camera.visible``)."""
    return bool(camera.visible(camera.world_to_camera(joints_world_m), margin_px, near_m).all())


def _checked_projection(placed_m: np.ndarray, camera: Camera, margin_px: float,
                        near_m: float) -> Projection | None:
    """``joints_visible`` of placed joints (n, J, 3) world metres, keeping what it
    computes: their Projection when every joint is visible, else None."""
    joints_camera = camera.world_to_camera(placed_m)
    ok, pixels = camera.visible_pixels(joints_camera, margin_px, near_m)
    if not ok.all():
        return None
    return Projection(joints_camera.astype(np.float32), pixels.astype(np.float32))


def place_sequence(joints_world_m: np.ndarray, rig: Rig, rng: np.random.Generator,
                   settings: PlacementConfig | None = None, *, views_per_sequence: int = 1,
                   root_joint: int = 0, candidates: int = 8) -> PlacementResult:
    """Find ``views_per_sequence`` placements of each clip of one sequence.

    Parameters
    ----------
    joints_world_m : (T, J, 3) float, metres, z-up world, floor z ~ 0
    rig : Rig, the cameras and the floor region
    rng : numpy.random.Generator, the only source of randomness (same state, same result)
    settings : PlacementConfig or None (the defaults): the rule (``method``), margin_px
        (pixels kept from the image border), near_m (least camera depth of every joint,
        m), max_retries (attempts per view), min_clip_frames (shortest clip a split may
        make; a shorter whole sequence is still tried), root_slack_m (m the root may leave
        the region; the trajectory centre stays in) and the view rule's root depth range
    views_per_sequence : int, views of each clip (on distinct cameras while any are left)
    root_joint : int, index of the root joint in J
    candidates : int, floor points tried per attempt (each draws a camera and a yaw)
    """
    settings = settings or PlacementConfig()
    joints = np.asarray(joints_world_m, dtype=np.float64)
    if joints.ndim != 3 or joints.shape[-1] != 3 or joints.shape[0] == 0:
        raise ValueError(f"joints_world_m must be (T, J, 3) with T > 0, got {joints.shape}")
    if not 0 <= root_joint < joints.shape[1]:
        raise ValueError(f"root_joint {root_joint} out of range for {joints.shape[1]} joints")
    if views_per_sequence < 1 or settings.max_retries < 1 or candidates < 1:
        raise ValueError("views_per_sequence, max_retries and candidates must be >= 1")
    if not np.all(np.isfinite(joints)):
        return PlacementResult([], "joint positions contain NaN or infinity",
                               dropped_frames=joints.shape[0])
    search = _Search(settings, root_joint, candidates)
    min_len = max(1, min(int(settings.min_clip_frames), joints.shape[0]))
    if settings.method == "view":
        return _place_in_view(joints, rig, rng, views_per_sequence, search, min_len)
    allowed = np.min(rig.region.size_m) + 2 * settings.root_slack_m
    pending = _spatial_clips(joints[:, root_joint, :2], allowed, min_len)
    result = PlacementResult([])
    failures: Counter[str] = Counter()
    while pending:
        start, stop = pending.pop(0)
        views = _place_views(joints, start, stop, rig, rng, views_per_sequence, search,
                             failures)
        if views:
            _extend(result, views)
            result.clips.append((start, stop))
            result.failed_views += views_per_sequence - len(views)
        elif stop - start >= 2 * min_len:
            middle = (start + stop) // 2
            pending[:0] = [(start, middle), (middle, stop)]
        else:
            result.dropped_frames += stop - start
    result.failures = dict(failures)
    if not result.placements:
        result.skipped_reason = _skip_reason(rig, min_len, settings.max_retries, failures)
    return result


@dataclass(frozen=True)
class _Search:
    """What one view's search needs: the settings, root joint and floor points per try."""

    settings: PlacementConfig
    root_joint: int
    candidates: int
    _tables: dict = field(default_factory=dict, compare=False, repr=False)
    _mains: dict = field(default_factory=dict, compare=False, repr=False)

    def main_direction(self, joints: np.ndarray, start: int, stop: int) -> np.ndarray:
        """``_main_direction`` of the root path of frames [start, stop) of joints
        (T, J, 3), computed once per range in this search (its sequence's)."""
        key = (start, stop)
        if key not in self._mains:
            self._mains[key] = _main_direction(joints[start:stop, self.root_joint, :2])
        return self._mains[key]

    def tables(self, cameras: Sequence[Camera]) -> CameraTables:
        """The fit test's ``CameraTables`` of these cameras (fit-test margin), looked up
        once per sequence (the cameras live as long as this search)."""
        key = tuple(id(camera) for camera in cameras)
        if key not in self._tables:
            self._tables[key] = camera_tables(cameras, _bounds(self.settings, _FIT_SLACK_PX))
        return self._tables[key]


def _skip_reason(rig: Rig, min_len: int, max_retries: int, failures: Counter[str]) -> str:
    causes = ", ".join(f"{cause}: {count}" for cause, count in failures.most_common())
    return (f"no clip of at least {min_len} frames fits a camera of rig {rig.name!r} "
            f"within {max_retries} tries each ({causes or 'no tries'})")


def _spatial_clips(root_xy: np.ndarray, extent_m: float, min_len: int) -> list[tuple[int, int]]:
    """Cut frames greedily so each clip's root x-y bounding box fits a square of extent_m.

    Pieces are at least min_len frames long (a fast mover's piece may then exceed the
    square; placement halving deals with it); a short tail joins the previous piece.
    """
    total = root_xy.shape[0]
    if math.hypot(*np.ptp(root_xy, axis=0)) <= extent_m:
        return [(0, total)]
    cuts, start = [], 0
    xs, ys = root_xy[:, 0].tolist(), root_xy[:, 1].tolist()  # floats: a fast Python loop
    x_lo = x_hi = xs[0]
    y_lo = y_hi = ys[0]
    for i in range(1, total):
        x_lo, x_hi = min(x_lo, xs[i]), max(x_hi, xs[i])
        y_lo, y_hi = min(y_lo, ys[i]), max(y_hi, ys[i])
        # The bounding box's diagonal bounds the path's diameter: a disc of that diameter
        # fits in the square whatever the yaw.
        if math.hypot(x_hi - x_lo, y_hi - y_lo) > extent_m and i - start >= min_len:
            cuts.append((start, i))
            start = i
            x_lo = x_hi = xs[i]
            y_lo = y_hi = ys[i]
    if cuts and total - start < min_len:
        cuts[-1] = (cuts[-1][0], total)
    else:
        cuts.append((start, total))
    return cuts


#: an accepted view: its placement and what the exact check projected
_Placed = tuple[Placement, Projection]


def _extend(result: PlacementResult, views: list[_Placed]) -> None:
    result.placements.extend(placement for placement, _ in views)
    result.projections.extend(projection for _, projection in views)


def _place_views(joints: np.ndarray, start: int, stop: int, rig: Rig,
                 rng: np.random.Generator, views: int, search: _Search,
                 failures: Counter[str], place: Any = None) -> list[_Placed]:
    """Up to ``views`` placements of frames [start, stop), on distinct cameras while any
    are left; empty when the first view fails (the caller then splits the clip).
    place: the one-view search (default ``_place_clip``, the region rule)."""
    place = place or _place_clip
    placed: list[_Placed] = []
    for _ in range(views):
        used = {p.camera_name for p, _ in placed}
        pool = [c for c in rig.cameras if c.name not in used] or list(rig.cameras)
        view = place(joints, start, stop, pool, rig, rng, search, failures)
        if view is None:
            if not placed:
                return []
            continue
        placed.append(view)
    return placed


def _place_clip(joints: np.ndarray, start: int, stop: int, pool: Sequence[Camera], rig: Rig,
                rng: np.random.Generator, search: _Search,
                failures: Counter[str]) -> _Placed | None:
    """One placement of frames [start, stop) on a camera of ``pool``, or None."""
    clip = joints[start:stop]
    settings = search.settings
    root_xy = clip[:, search.root_joint, :2]
    pivot = (root_xy.min(0) + root_xy.max(0)) / 2
    relative = clip - np.append(pivot, 0.0)
    coarse = relative[_coarse_frames(len(clip))].reshape(-1, 3)
    for attempt in range(1, settings.max_retries + 1):
        camera = pool[int(rng.integers(len(pool)))]
        yaw = float(rng.uniform(-math.pi, math.pi))
        turn = yaw_matrix(yaw)
        box = _target_box(relative[:, search.root_joint, :2] @ turn[:2, :2].T, rig,
                          settings.root_slack_m)
        if box is None:
            failures[FAIL_REGION] += 1
            continue
        target = _pick_target(coarse @ turn.T, box, camera, rng, search)
        if target is None:
            failures[FAIL_VIEW] += 1
            continue
        offset = np.append(target - turn[:2, :2] @ pivot, 0.0)
        placement = Placement(camera, yaw, offset, start, stop, attempt)
        # Check what apply_placement will reproduce, not the coarse stand-in.
        projection = _checked_projection(apply_placement(joints, placement), camera,
                                         settings.margin_px, settings.near_m)
        if projection is not None:
            return placement, projection
        failures[FAIL_FULL] += 1
    return None


def _coarse_frames(count: int, most: int = 16) -> np.ndarray:
    """Evenly spread frame indices (first and last included) for the cheap pre-check."""
    return np.unique(np.linspace(0, count - 1, min(count, most)).round().astype(int))


def _target_box(root_turned_xy: np.ndarray, rig: Rig,
                slack_m: float) -> tuple[np.ndarray, np.ndarray] | None:
    """Floor box (lo (2,), hi (2,)) of centre positions keeping the root in bounds.

    The centre itself stays in the region; the root path (relative to the centre, turned)
    stays in the region grown by slack_m. None when no position works.
    """
    region = rig.region
    lo = np.maximum(region.lo_m, region.lo_m - slack_m - root_turned_xy.min(0))
    hi = np.minimum(region.hi_m, region.hi_m + slack_m - root_turned_xy.max(0))
    if np.any(lo > hi):
        return None
    return lo, hi


def _pick_target(coarse_turned: np.ndarray, box: tuple[np.ndarray, np.ndarray],
                 camera: Camera, rng: np.random.Generator,
                 search: _Search) -> np.ndarray | None:
    """A floor point (2,) in box where the coarse joints (N, 3) are all visible, or None."""
    settings = search.settings
    targets = rng.uniform(box[0], box[1], size=(search.candidates, 2))
    moved = coarse_turned[None] + np.pad(targets, ((0, 0), (0, 1)))[:, None]
    points = camera.world_to_camera(moved)
    # the first candidate whose every joint is visible (``Camera.visible``), the cheap
    # pinhole half of the test first for all, the lens only for those that pass it
    for c in np.flatnonzero(camera.pinhole_visible(points, settings.margin_px,
                                                   settings.near_m).all(axis=1)):
        if camera.visible_pixels(points[c], settings.margin_px, settings.near_m)[0].all():
            return targets[c]
    return None


# ------------------------------------------------------------------ the view rule

#: yaws (evenly spaced) tried per camera, besides the two along the path's main direction:
#: when placing a view, and when testing whether a clip fits at all
_GRID_YAWS, _FIT_YAWS = 24, 12
#: frames (evenly spread, ends included) the fit test looks at; the placement uses all
_FIT_FRAMES = 48
#: fit frames whose b screens out the cameras a clip clearly does not fit
_SCREEN_FRAMES = 8
#: extra pixels the fit test keeps from the border, for the motion between its frames
_FIT_SLACK_PX = 2.0
#: room (m) a clip must leave around its offset to pass the fit test: a clip that only
#: just fits one camera would seldom fit the others, nor leave the offset any freedom
_FIT_ROOM_M = 0.1


def _bounds(settings: PlacementConfig, extra_px: float = 0.0) -> ViewBounds:
    return ViewBounds(settings.margin_px + extra_px, settings.near_m,
                      settings.min_root_depth_m, settings.max_root_depth_m)


def _place_in_view(joints: np.ndarray, rig: Rig, rng: np.random.Generator, views: int,
                   search: _Search, min_len: int) -> PlacementResult:
    """``place_sequence`` under the view rule: longest fitting clips, each placed alone."""
    result = PlacementResult([])
    failures: Counter[str] = Counter()
    covered = np.zeros(len(joints), dtype=bool)
    for start, stop in _view_clips(joints, rig, search, min_len):
        while True:
            placed = _place_views(joints, start, stop, rig, rng, views, search, failures,
                                  place=_place_clip_in_view)
            if placed or stop - start <= min_len:
                break
            # the fit test looked at some frames only: try a little shorter
            stop = max(start + min_len, start + (stop - start) * 4 // 5)
        if placed:
            _extend(result, placed)
            result.clips.append((start, stop))
            result.failed_views += views - len(placed)
            covered[start:stop] = True
    result.dropped_frames = int((~covered).sum())
    result.failures = dict(failures)
    if not result.placements:
        result.skipped_reason = _skip_reason(rig, min_len, search.settings.max_retries,
                                             failures)
    return result


def _view_clips(joints: np.ndarray, rig: Rig, search: _Search,
                min_len: int) -> list[tuple[int, int]]:
    """Frame ranges under the view rule: from each start the longest clip that fits some
    camera (lengths doubled from min_len until one fails, then bisected to 2 %); a start
    where even min_len frames do not fit is skipped by a quarter of min_len; a tail under
    min_len becomes the last min_len frames, overlapping the clip before it.

    The search of ``_view_clips_reference``, step for step; the fit tests it will (or
    may) ask next are answered together beforehand (``_FitAnswers``), which is cheaper
    than one at a time."""
    total = len(joints)
    fits = _FitAnswers(joints, rig, search)
    clips: list[tuple[int, int]] = []
    start = 0
    while start < total:
        if total - start < min_len:  # only after a clip
            tail = (total - min_len, total)
            if fits(*tail):
                clips.append(tail)
            break
        fits.ask(start, _doublings(start, min_len, total))
        if not fits(start, start + min_len):
            start += max(1, min_len // 4)
            continue
        good, bad = start + min_len, None
        while bad is None and good < total:
            longer = min(total, start + 2 * (good - start))
            if fits(start, longer):
                good = longer
            else:
                bad = longer
        while bad is not None and bad - good > max(1, (good - start) // 50):
            middle = (good + bad) // 2
            # this step's test and both tests the next step may make
            fits.ask(start, [middle, (middle + bad) // 2, (good + middle) // 2])
            good, bad = (middle, bad) if fits(start, middle) else (good, middle)
        clips.append((start, good))
        start = good
    return clips


def _doublings(start: int, min_len: int, total: int) -> list[int]:
    """The stops the doubling from start tries: start + min_len, then twice as long, ...
    up to total."""
    stops = [start + min_len]
    while stops[-1] < total:
        stops.append(min(total, start + 2 * (stops[-1] - start)))
    return stops


class _FitAnswers:
    """``_fits`` of one sequence, memoised, with ``ask`` to start several at once: the
    rig's first camera for all of them in one pass, the other cameras only for a test
    that is called and that the first camera does not pass (see ``_fits_many``)."""

    def __init__(self, joints: np.ndarray, rig: Rig, search: _Search) -> None:
        self.joints, self.rig, self.search = joints, rig, search
        self.known: dict[tuple[int, int], bool] = {}
        self.pending: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}

    def ask(self, start: int, stops: Sequence[int]) -> None:
        """Try the first camera for the tests of [start, stop) not tried yet."""
        todo = sorted({stop for stop in stops if (start, stop) not in self.known
                       and (start, stop) not in self.pending})
        if not todo:
            return
        for stop, (fits, points, main) in zip(todo, _first_camera_fits(
                self.joints, start, todo, self.rig, self.search), strict=True):
            if fits:
                self.known[(start, stop)] = True
            else:
                self.pending[(start, stop)] = (points, main)

    def __call__(self, start: int, stop: int) -> bool:
        self.ask(start, [stop])
        if (start, stop) in self.pending:
            points, main = self.pending.pop((start, stop))
            self.known[(start, stop)] = _fits_other_cameras(points, main, self.rig,
                                                            self.search)
        return self.known[(start, stop)]


def _view_clips_reference(joints: np.ndarray, rig: Rig, search: _Search,
                          min_len: int) -> list[tuple[int, int]]:
    """``_view_clips`` one ``_fits_reference`` at a time (the obvious form)."""
    total = len(joints)
    clips: list[tuple[int, int]] = []
    start = 0
    while start < total:
        if total - start < min_len:  # only after a clip
            tail = (total - min_len, total)
            if _fits_reference(joints, *tail, rig, search):
                clips.append(tail)
            break
        if not _fits_reference(joints, start, start + min_len, rig, search):
            start += max(1, min_len // 4)
            continue
        good, bad = start + min_len, None
        while bad is None and good < total:
            longer = min(total, start + 2 * (good - start))
            if _fits_reference(joints, start, longer, rig, search):
                good = longer
            else:
                bad = longer
        while bad is not None and bad - good > max(1, (good - start) // 50):
            middle = (good + bad) // 2
            good, bad = (middle, bad) if _fits_reference(joints, start, middle, rig, search) \
                else (good, middle)
        clips.append((start, good))
        start = good
    return clips


def _fit_frames(start: int, stop: int) -> np.ndarray:
    """Up to _FIT_FRAMES evenly spread frame indices of [start, stop), ends included."""
    return start + _spread(stop - start)


@functools.lru_cache(maxsize=4096)
def _spread(count: int) -> np.ndarray:
    spread = np.unique(np.linspace(0, count - 1, min(count, _FIT_FRAMES)).round().astype(int))
    spread.flags.writeable = False  # shared by every caller
    return spread


def _grid_yaws(root_xy: np.ndarray, camera: Camera, phase: float,
               count: int = _GRID_YAWS) -> np.ndarray:
    """(2 + count,) yaws (rad, in [-pi, pi)): first the two that turn the root path's
    main direction (root_xy (T, 2)) onto the camera's floor viewing direction, then an
    even grid of count starting at phase."""
    return _yaws_along(_main_direction(root_xy), camera, phase, count)


def _main_direction(root_xy: np.ndarray) -> np.ndarray:
    """Unit (2,) direction of the largest spread of a root path (T, 2)."""
    centred = root_xy - root_xy.mean(0)
    return np.linalg.eigh(centred.T @ centred)[1][:, -1]


def _yaws_along(main: np.ndarray, camera: Camera, phase: float, count: int) -> np.ndarray:
    """``_grid_yaws`` from the path's main direction (2,)."""
    view = camera.axis_world[:2]
    along = math.atan2(view[1], view[0]) - math.atan2(main[1], main[0])
    yaws = np.concatenate([[along, along + math.pi],
                           phase + 2 * math.pi * np.arange(count) / count])
    return (yaws + math.pi) % (2 * math.pi) - math.pi


def _turns(yaws: np.ndarray) -> np.ndarray:
    """(Y, 3, 3) rotations about world z by the yaws (Y,) rad."""
    return np.stack([yaw_matrix(float(y)) for y in yaws])


def _fitting_yaws_reference(points: np.ndarray, camera: Camera, yaws: np.ndarray,
                            search: _Search, first_only: bool = False,
                            room_m: float = 0.0) -> list[int]:
    """Indices of the yaws (Y,) for which some floor offset keeps points (T, J, 3) in
    view of camera (fit-test margin), with every offset within room_m of it fine too;
    with first_only, stop at the first. The obvious one polygon per yaw; ``_fitting``
    gives the same answers for many cameras at once."""
    normals, b = _room_half_planes(points, camera, yaws, search, room_m)
    found = []
    for i in np.flatnonzero(depth_feasible(b)):
        if len(polygon(normals, b[i])) >= 3:
            found.append(int(i))
            if first_only:
                break
    return found


def _room_half_planes(points: np.ndarray, camera: Camera, yaws: np.ndarray,
                      search: _Search, room_m: float) -> tuple[np.ndarray, np.ndarray]:
    """``half_planes`` of the fit test (fit-test margin), the polygon shrunk by room_m."""
    normals, b = half_planes(points, _turns(yaws), search.root_joint, camera,
                             _bounds(search.settings, _FIT_SLACK_PX))
    return normals, b - room_m * np.linalg.norm(normals, axis=1)


def _fitting(points: np.ndarray, camera: Camera, yaws: np.ndarray, search: _Search,
             room_m: float = 0.0) -> np.ndarray:
    """Bool (Y,): the yaws (Y,) that fit points (T, J, 3) in view of camera, as
    ``_fitting_yaws_reference`` decides them (``InradiusBounds``; the reference asked only
    where the bounds leave it undecided)."""
    tables = search.tables([camera])
    b = tables.b(points, yaws[None], search.root_joint)[0] - _room(tables, room_m)[0]
    return _decide(points, camera, yaws, search, room_m, tables.normals[0], b)


def _room(tables: CameraTables, room_m: float) -> np.ndarray:
    """(C, 1, 7) metres each b row moves in to shrink the polygons by room_m."""
    return room_m * np.linalg.norm(tables.normals, axis=-1)[:, None]


def _decide(points: np.ndarray, camera: Camera, yaws: np.ndarray, search: _Search,
            room_m: float, normals: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Bool (Y,) fit decisions of one camera's yaws (Y,) from its normals (7, 2) and b
    (Y, 7) (shrunk by room_m, to rounding); the undecided ones by the reference."""
    decided = inradius_bounds(normals).decisions(b)
    undecided = np.flatnonzero(decided == UNDECIDED)
    if len(undecided):
        ref_normals, ref_b = _room_half_planes(points, camera, yaws, search, room_m)
        for i in undecided:
            decided[i] = bool(depth_feasible(ref_b[i])) and \
                len(polygon(ref_normals, ref_b[i])) >= 3
    return decided == FITS


def _fits(joints: np.ndarray, start: int, stop: int, rig: Rig, search: _Search) -> bool:
    """Whether frames [start, stop) fit some camera of the rig at some grid yaw: the
    answer of ``_fits_reference`` (whether any (camera, yaw) fits does not depend on the
    order they are tried in). The rig's first camera first (``_first_camera_fits``: it
    is the one that fits, most often), then the others (``_fits_other_cameras``)."""
    fits, points, main = _first_camera_fits(joints, start, [stop], rig, search)[0]
    return fits or _fits_other_cameras(points, main, rig, search)


def _first_camera_fits(joints: np.ndarray, start: int, stops: Sequence[int], rig: Rig,
                       search: _Search) -> list[tuple[bool, np.ndarray, np.ndarray]]:
    """Per stop, whether frames [start, stop) fit the rig's first camera at a grid yaw,
    all stops in one pass, with the clip's fit points (T, J, 3) and main direction (2,)
    for ``_fits_other_cameras``."""
    points = [joints[_fit_frames(start, stop)] for stop in stops]
    mains = [search.main_direction(joints, start, stop) for stop in stops]
    first = rig.cameras[0]
    yaws = np.stack([_yaws_along(main, first, 0.0, _FIT_YAWS) for main in mains])
    tables = search.tables([first])
    # equal frame counts for one pass: repeating a frame leaves every minimum as it is
    most = max(len(p) for p in points)
    stacked = np.stack([np.concatenate([p, p[-1:].repeat(most - len(p), axis=0)])
                        for p in points])
    b = tables.b_stacked(stacked, yaws, search.root_joint) - _room(tables, _FIT_ROOM_M)
    decided = tables.bounds[0].decisions(b.reshape(-1, 7)).reshape(yaws.shape)
    fits = (decided == FITS).any(axis=1)
    for k in np.flatnonzero(~fits & (decided == UNDECIDED).any(axis=1)):
        fits[k] = _decide(points[k], first, yaws[k], search, _FIT_ROOM_M,
                          tables.normals[0], b[k]).any()
    return [(bool(fits[k]), points[k], mains[k]) for k in range(len(stops))]


def _fits_other_cameras(points: np.ndarray, main: np.ndarray, rig: Rig,
                        search: _Search) -> bool:
    """Whether the fit points (T, J, 3) of a clip whose root path runs along main (2,)
    fit a camera of the rig other than the first: b of every other camera from the
    first and last fit frames only (b of fewer points is larger, so where even that
    polygon is clearly empty, the full one is too), then the cameras left, most
    promising first, on all the fit frames until one fits."""
    cameras = rig.cameras
    tables = search.tables(cameras)
    yaws = _yaws_along_many(main, tables.axes_xy, _FIT_YAWS)             # (C, Y)
    room = _room(tables, _FIT_ROOM_M)
    ends = tables.b(points[[0, -1]], yaws, search.root_joint) - room
    alive = (tables.upper_m(ends) >= -CLEAR_M).any(axis=1)
    alive[0] = False
    which = np.flatnonzero(alive)
    if not len(which):
        return False
    b = tables.b(points, yaws[which], search.root_joint, which) - room[which]
    order = np.argsort(-tables.upper_m(b, which).max(axis=1), kind="stable")
    for k in order:
        c = which[k]
        if _decide(points, cameras[c], _yaws_along(main, cameras[c], 0.0, _FIT_YAWS),
                   search, _FIT_ROOM_M, tables.normals[c], b[k]).any():
            return True
    return False


def _yaws_along_many(main: np.ndarray, axes_xy: np.ndarray, count: int) -> np.ndarray:
    """``_yaws_along`` (phase 0) of many cameras at once, to rounding: main (2,), the
    cameras' optical axes on the floor (C, 2) -> yaws (C, 2 + count) rad."""
    along = np.arctan2(axes_xy[:, 1], axes_xy[:, 0]) - math.atan2(main[1], main[0])
    grid = np.broadcast_to(2 * math.pi * np.arange(count) / count, (len(axes_xy), count))
    yaws = np.concatenate([along[:, None], along[:, None] + math.pi, grid], axis=1)
    return (yaws + math.pi) % (2 * math.pi) - math.pi


def _fits_reference(joints: np.ndarray, start: int, stop: int, rig: Rig,
                    search: _Search) -> bool:
    """``_fits`` camera by camera, one polygon per yaw (the obvious form)."""
    points = joints[_fit_frames(start, stop)]
    root_xy = joints[start:stop, search.root_joint, :2]
    return any(_fitting_yaws_reference(points, camera,
                                       _grid_yaws(root_xy, camera, 0.0, _FIT_YAWS), search,
                                       True, _FIT_ROOM_M) for camera in rig.cameras)


def _place_clip_in_view(joints: np.ndarray, start: int, stop: int, pool: Sequence[Camera],
                        rig: Rig, rng: np.random.Generator, search: _Search,
                        failures: Counter[str]) -> _Placed | None:
    """One placement of frames [start, stop) under the view rule, or None: per attempt a
    camera of pool, a yaw among the fitting ones of a grid at a random phase, an offset
    drawn uniformly from the polygon of all frames, then the exact check."""
    settings = search.settings
    clip = joints[start:stop]
    points = joints[_fit_frames(start, stop)]
    for attempt in range(1, settings.max_retries + 1):
        camera = pool[int(rng.integers(len(pool)))]
        yaws = _yaws_along(search.main_direction(joints, start, stop), camera,
                           float(rng.uniform(-math.pi, math.pi)), _GRID_YAWS)
        fitting = np.flatnonzero(_fitting(points, camera, yaws, search)).tolist()
        if not fitting:
            failures[FAIL_VIEW] += 1
            continue
        yaw = float(yaws[fitting[int(rng.integers(len(fitting)))]])
        # half a pixel to spare: the exact check below must not fail on rounding
        normals, b = half_planes(clip, _turns([yaw]), search.root_joint, camera,
                                 _bounds(settings, 0.5))
        poly = polygon(normals, b[0])
        if len(poly) < 3:
            failures[FAIL_FULL] += 1
            continue
        offset = np.append(sample(poly, rng), 0.0)
        placement = Placement(camera, yaw, offset, start, stop, attempt)
        placed = apply_placement(joints, placement)
        depth = camera.world_to_camera(placed[:, search.root_joint])[:, 2]
        if depth.min() >= settings.min_root_depth_m and \
                depth.max() <= settings.max_root_depth_m:
            projection = _checked_projection(placed, camera, settings.margin_px,
                                             settings.near_m)
            if projection is not None:
                return placement, projection
        failures[FAIL_FULL] += 1
    return None
