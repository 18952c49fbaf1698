"""Rigs: cameras sharing one world and the floor region where subjects may stand."""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import ConfigError
from .batch import stack_cameras, world_to_camera_batch
from .camera import Camera


@dataclass
class Region:
    """Axis-aligned floor rectangle where subjects may stand, world metres (z-up, floor z=0).

    x_m, y_m: (2,) [min, max] along world x and y.
    """

    x_m: np.ndarray
    y_m: np.ndarray

    def __post_init__(self) -> None:
        self.x_m = np.array(self.x_m, dtype=np.float64).reshape(-1)
        self.y_m = np.array(self.y_m, dtype=np.float64).reshape(-1)
        for name, span in (("x_m", self.x_m), ("y_m", self.y_m)):
            if span.shape != (2,) or not np.all(np.isfinite(span)) or span[0] > span[1]:
                raise ValueError(f"region {name} must be [min, max] with min <= max, got {span}")

    @property
    def lo_m(self) -> np.ndarray:
        """(2,) lower corner (x, y)."""
        return np.array([self.x_m[0], self.y_m[0]])

    @property
    def hi_m(self) -> np.ndarray:
        """(2,) upper corner (x, y)."""
        return np.array([self.x_m[1], self.y_m[1]])

    @property
    def size_m(self) -> np.ndarray:
        """(2,) side lengths along x and y."""
        return self.hi_m - self.lo_m

    @property
    def centre_m(self) -> np.ndarray:
        """(3,) centre on the floor (z = 0)."""
        return np.append((self.lo_m + self.hi_m) / 2, 0.0)

    def contains(self, xy_m: np.ndarray, tol_m: float = 1e-9) -> np.ndarray:
        """Bool (...,) for floor points (..., 2) (or (..., 3); z is ignored)."""
        xy = np.asarray(xy_m, dtype=np.float64)[..., :2]
        return np.all((xy >= self.lo_m - tol_m) & (xy <= self.hi_m + tol_m), axis=-1)

    def to_dict(self) -> dict[str, list[float]]:
        return {"x_m": self.x_m.tolist(), "y_m": self.y_m.tolist()}


@dataclass
class Rig:
    """A set of cameras sharing one world (z-up, metres) and a placement region.

    Behaves as a sequence of cameras: ``len(rig)``, ``rig[0]``, ``rig["S1/54138969"]``,
    ``for camera in rig``. region_derived: True when the region came from ``derive_region``.
    """

    name: str
    cameras: list[Camera]
    region: Region
    region_derived: bool = False

    def __len__(self) -> int:
        return len(self.cameras)

    def __iter__(self) -> Iterator[Camera]:
        return iter(self.cameras)

    def __getitem__(self, key: int | str) -> Camera:
        if isinstance(key, str):
            return self.camera(key)
        return self.cameras[key]

    def camera(self, name: str) -> Camera:
        """The camera called ``name`` (KeyError naming the rig otherwise)."""
        for camera in self.cameras:
            if camera.name == name:
                return camera
        raise KeyError(f"rig {self.name!r} has no camera {name!r}")

    @property
    def names(self) -> list[str]:
        return [camera.name for camera in self.cameras]

    def to_dict(self) -> dict[str, Any]:
        """Plain dict in the rig YAML schema (R, t form)."""
        return {"name": self.name, "region": self.region.to_dict(),
                "cameras": [camera.to_dict() for camera in self.cameras]}


def derive_region(cameras: Sequence[Camera], pole_height_m: float = 1.8,
                  max_half_extent_m: float = 10.0) -> Region:
    """Floor rectangle seen by the cameras, for rigs that declare no ``region``.

    Why not where the optical axes meet the floor: studio cameras are tilted only a few
    degrees, so their axes reach z = 0 metres beyond the subject (Human3.6M: about 7 m from
    each camera, past the middle of the stage). Instead:
    1. centre: the point nearest (least squares) to all optical axes, dropped onto the floor;
       with one camera, parallel axes, or a point behind a camera: the mean over cameras of
       the floor point below where the axis is 1 m above the floor (or 4 m ahead);
    2. extent: the largest-area rectangle centred there such that a vertical pole from the
       floor to ``pole_height_m`` at each corner is inside every camera's image (pinhole).
       The set of floor points whose pole is visible is convex, so checking the four
       corners is enough; the aspect ratio is searched over 15 values, the size by bisection.
    Cameras that cannot see a pole at the centre are left out of step 2.
    The search runs once per distinct cameras and settings in a process (a run loads its
    rig in several places); each call gets its own Region.
    """
    key = (pole_height_m, max_half_extent_m,
           tuple((c.width, c.height, c.fx, c.fy, c.cx, c.cy, c.R.tobytes(), c.t.tobytes())
                 for c in cameras))
    if key not in _REGIONS:
        _REGIONS[key] = _derive_region(cameras, pole_height_m, max_half_extent_m)
    found = _REGIONS[key]
    return Region(x_m=found.x_m.copy(), y_m=found.y_m.copy())


#: ``derive_region`` results by cameras and settings
_REGIONS: dict[tuple, Region] = {}


def _derive_region(cameras: Sequence[Camera], pole_height_m: float,
                   max_half_extent_m: float) -> Region:
    centre = _axes_meeting_point(cameras)
    seeing = [c for c in cameras
              if _poles_visible(stack_cameras([c]), centre[None], pole_height_m)]
    if not seeing:
        raise ConfigError("cannot derive a placement region: no camera sees a standing person "
                          f"at the optical axes' meeting point {np.round(centre, 2).tolist()}; "
                          "declare `region:` in the rig file")
    signs = np.array([[-1.0, -1.0], [-1.0, 1.0], [1.0, -1.0], [1.0, 1.0]])
    params = stack_cameras(seeing)
    best = np.zeros(2)
    for angle in np.linspace(0.0, np.pi / 2, 17)[1:-1]:
        direction = np.array([np.cos(angle), np.sin(angle)])
        top = max_half_extent_m / direction.max()
        scale = _largest_scale(lambda s, d=direction: _poles_visible(
            params, centre + signs * (s * d), pole_height_m), top)
        if np.prod(scale * direction) > np.prod(best):
            best = scale * direction
    half = np.floor(best * 100) / 100  # whole centimetres, inside the found size
    return Region(x_m=np.round(centre[0] + np.array([-half[0], half[0]]), 3),
                  y_m=np.round(centre[1] + np.array([-half[1], half[1]]), 3))


def _largest_scale(ok: Any, top: float, steps: int = 20) -> float:
    """Largest s in [0, top] with ok(s), for ok true on an interval starting at 0."""
    if ok(top):
        return top
    lo, hi = 0.0, top
    for _ in range(steps):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return lo


def _axes_meeting_point(cameras: Sequence[Camera]) -> np.ndarray:
    """(2,) floor point under the least-squares meeting point of the optical axes."""
    centres = np.stack([c.centre_m for c in cameras])
    axes = np.stack([c.axis_world for c in cameras])
    # Sum over cameras of the projectors orthogonal to each axis: singular when parallel.
    projectors = np.eye(3) - axes[:, :, None] * axes[:, None, :]
    a = projectors.sum(0)
    b = (projectors @ centres[:, :, None]).sum(0)[:, 0]
    if len(cameras) > 1 and np.linalg.cond(a) < 1e6:
        point = np.linalg.solve(a, b)
        if np.all(((point - centres) * axes).sum(-1) > 0):
            return point[:2]
    return np.mean([_look_point(c) for c in cameras], axis=0)


def _look_point(camera: Camera, look_height_m: float = 1.0, fallback_m: float = 4.0) -> np.ndarray:
    """(2,) floor point below where one camera's axis is ``look_height_m`` above the floor."""
    centre, axis = camera.centre_m, camera.axis_world
    if abs(axis[2]) > 1e-6:
        s = (look_height_m - centre[2]) / axis[2]
        if 0 < s < 20.0:
            return (centre + s * axis)[:2]
    flat = axis[:2] / max(np.linalg.norm(axis[:2]), 1e-9)
    return centre[:2] + fallback_m * flat


def _poles_visible(params: Mapping[str, np.ndarray], xy_m: np.ndarray, height_m: float) -> bool:
    """True when vertical poles (0 to height_m) at floor points (M, 2) are inside every image.

    params: ``stack_cameras`` of the N cameras. Pinhole projection, no margin, at least
    0.1 m in front of each camera.
    """
    ends = np.concatenate([np.pad(xy_m, ((0, 0), (0, 1))),
                           np.pad(xy_m, ((0, 0), (0, 1)), constant_values=height_m)])
    count = len(params["t"])
    points = world_to_camera_batch(np.broadcast_to(ends, (count,) + ends.shape), params)
    z = points[..., 2]
    if not np.all(z > 0.1):
        return False
    uv = points[..., :2] / z[..., None] * params["f"][:, None] + params["c"][:, None]
    size = np.stack([params["width"], params["height"]], axis=-1)[:, None]
    return bool(np.all((uv >= 0) & (uv <= size)))
