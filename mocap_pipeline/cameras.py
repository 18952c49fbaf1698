"""Camera model, lens distortion, 2D normalisation and camera rigs.

Frames and units (used everywhere in this module):
- World: z-up, metres, floor near z = 0 (AMASS; Human3.6M after mm -> m; MPI-INF-3DHP
  after its y-up mm world is turned z-up, see ``Y_UP_TO_Z_UP``).
- Camera frame: x right, y down, z forward (the optical axis), metres.
  ``X_cam = R @ X_world + t``; the camera centre is ``C = -R.T @ t``.
- Pixels: u right, v down, as in the dataset's images.

Lens models (``Camera.distortion_model``), on x = X/Z, y = Y/Z, r2 = x^2 + y^2,
radial = 1 + k1 r2 + k2 r2^2 + k3 r2^3:
- ``"h36m"`` (default), the Human3.6M release's model, exactly as written in its
  calibration: tan = p1 x + p2 y; x' = x (radial + tan) + p1 r2; y' = y (radial + tan) + p2 r2.
- ``"opencv"`` (Brown-Conrady, as OpenCV and Bouguet's toolbox): x' = x radial + 2 p1 x y +
  p2 (r2 + 2 x^2); y' = y radial + p1 (r2 + 2 y^2) + 2 p2 x y. Used for MPI-INF-3DHP.
Then u = fx x' + cx, v = fy y' + cy. One formula serves NumPy and torch (``_lens``).

Rigs: ``load_rig`` returns a ``Rig`` (a sequence of ``Camera`` plus a floor ``Region`` where
subjects may stand). Rig YAML schema: see ``load_rig``.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import yaml

from .errors import BadInput, ConfigError
from .rotations import quat_to_matrix

if TYPE_CHECKING:
    import torch

DISTORTION_MODELS = ("h36m", "opencv")

#: Rotation taking MPI-INF-3DHP's y-up world axes to ours (z-up): (x, y, z) -> (x, -z, y).
#: A proper rotation (det +1), so handedness is kept; the dataset's floor y = 0 becomes z = 0.
Y_UP_TO_Z_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])

_WORLD_UP = np.array([0.0, 0.0, 1.0])
_CAMERA_FIELDS = ("name", "width", "height", "fx", "fy", "cx", "cy", "k", "p", "R", "t",
                  "distortion_model")


# --------------------------------------------------------------------------- rotations


def quat_wxyz_to_matrix(q_wxyz: Sequence[float] | np.ndarray) -> np.ndarray:
    """Rotation matrix (3, 3) of a quaternion (w, x, y, z); normalised first.

    The matrix rotates vectors the way the quaternion does (``v' = q v q*``).
    """
    q = np.asarray(q_wxyz, dtype=np.float64)
    norm = np.linalg.norm(q)
    if q.shape != (4,) or not np.isfinite(norm) or norm < 1e-8:
        raise ValueError(f"expected a non-zero quaternion (w, x, y, z), got {q_wxyz!r}")
    return quat_to_matrix(q / norm)


def nearest_rotation(m: np.ndarray) -> np.ndarray:
    """Closest proper rotation (3, 3) to ``m`` in the Frobenius norm (SVD).

    Calibration files print rotations with ~7 digits; this removes the rounding.
    """
    u, _, vt = np.linalg.svd(np.asarray(m, dtype=np.float64))
    d = np.sign(np.linalg.det(u @ vt))
    return u @ np.diag([1.0, 1.0, d]) @ vt


def look_at_rotation(centre_m: np.ndarray, target_m: np.ndarray,
                     up: np.ndarray = _WORLD_UP) -> np.ndarray:
    """World-to-camera rotation (3, 3) of a camera at ``centre_m`` aimed at ``target_m``.

    No roll: the camera's x axis stays horizontal (perpendicular to ``up``), y points down.
    """
    forward = np.asarray(target_m, float) - np.asarray(centre_m, float)
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, up)
    if np.linalg.norm(right) < 1e-6:
        raise ValueError("look_at: the viewing direction is parallel to the up vector")
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    return np.stack([right, down, forward])


# --------------------------------------------------------------------------- lens model


def _where(mask: Any, a: Any, b: Any) -> Any:
    """``mask ? a : b`` for a Python bool, a NumPy array or a torch tensor."""
    if isinstance(mask, (bool, np.bool_)):
        return a if mask else b
    if isinstance(mask, np.ndarray):
        return np.where(mask, a, b)
    import torch

    return torch.where(mask, a, b)


def _lens(x: Any, y: Any, k: Any, p: Any, opencv: Any) -> tuple[Any, Any]:
    """Distort normalised coordinates x = X/Z, y = Y/Z (see the module docstring).

    Only arithmetic is used, so x, y, k, p may be NumPy arrays or torch tensors. k (..., 3),
    p (..., 2) broadcast against x; ``opencv`` is a bool or a boolean mask like x.
    """
    k1, k2, k3 = k[..., 0], k[..., 1], k[..., 2]
    p1, p2 = p[..., 0], p[..., 1]
    r2 = x * x + y * y
    radial = 1 + k1 * r2 + k2 * r2**2 + k3 * r2**3
    tan = p1 * x + p2 * y
    x_h36m = x * (radial + tan) + p1 * r2
    y_h36m = y * (radial + tan) + p2 * r2
    if opencv is False:
        return x_h36m, y_h36m
    x_cv = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    y_cv = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return _where(opencv, x_cv, x_h36m), _where(opencv, y_cv, y_h36m)


def _pixels(points: Any, f: Any, c: Any, k: Any, p: Any, opencv: Any, distort: bool) -> Any:
    """Pixels (..., 2) of camera-frame points (..., 3); parameters broadcast as in ``_lens``."""
    z = points[..., 2]
    x, y = points[..., 0] / z, points[..., 1] / z
    if distort:
        x, y = _lens(x, y, k, p, opencv)
    u = f[..., 0] * x + c[..., 0]
    v = f[..., 1] * y + c[..., 1]
    if isinstance(u, np.ndarray) or np.isscalar(u):
        return np.stack([u, v], axis=-1)
    import torch

    return torch.stack([u, v], dim=-1)


# --------------------------------------------------------------------------- camera


@dataclass
class Camera:
    """A calibrated camera.

    name: e.g. ``S1/54138969``. width, height: image size, pixels.
    fx, fy: focal lengths, pixels; cx, cy: principal point, pixels.
    k: (3,) radial k1, k2, k3; p: (2,) tangential p1, p2 (see ``distortion_model``).
    R: (3, 3) world-to-camera rotation; t: (3,) metres; ``X_cam = R @ X_world + t``.
    distortion_model: ``"h36m"`` (the Human3.6M release's model) or ``"opencv"``.
    """

    name: str
    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    k: np.ndarray
    p: np.ndarray
    R: np.ndarray
    t: np.ndarray
    distortion_model: str = "h36m"

    def __post_init__(self) -> None:
        self.name = str(self.name)
        self.width, self.height = int(self.width), int(self.height)
        self.fx, self.fy, self.cx, self.cy = map(float, (self.fx, self.fy, self.cx, self.cy))
        self.k = _vector(self.k, 3, "k", self.name)
        self.p = _vector(self.p, 2, "p", self.name)
        self.R = np.array(self.R, dtype=np.float64).reshape(3, 3)
        self.t = _vector(self.t, 3, "t", self.name)
        self._validate()

    def _validate(self) -> None:
        where = f"camera {self.name!r}"
        if self.width <= 0 or self.height <= 0:
            raise ValueError(f"{where}: image size must be positive, "
                             f"got {self.width}x{self.height}")
        if not (self.fx > 0 and self.fy > 0 and math.isfinite(self.cx + self.cy)):
            raise ValueError(f"{where}: focal lengths must be positive and finite")
        error = np.abs(self.R @ self.R.T - np.eye(3)).max()
        if not (error < 1e-5 and np.linalg.det(self.R) > 0):
            raise ValueError(f"{where}: R is not a rotation (|R R^T - I| = {error:.2g}, "
                             f"det = {np.linalg.det(self.R):.3f})")
        if self.distortion_model not in DISTORTION_MODELS:
            raise ValueError(f"{where}: distortion_model {self.distortion_model!r} is not one "
                             f"of {', '.join(DISTORTION_MODELS)}")

    # ----- frames

    @property
    def centre_m(self) -> np.ndarray:
        """Camera centre (3,) in world metres: ``C = -R.T @ t``."""
        return -self.R.T @ self.t

    @property
    def axis_world(self) -> np.ndarray:
        """Unit optical axis (3,) in world coordinates (the camera's +z)."""
        return self.R[2].copy()

    def world_to_camera(self, points_world_m: np.ndarray) -> np.ndarray:
        """World points (..., 3), metres -> camera frame (..., 3): x right, y down, z forward."""
        return np.asarray(points_world_m, dtype=np.float64) @ self.R.T + self.t

    def camera_to_world(self, points_camera_m: np.ndarray) -> np.ndarray:
        """Camera-frame points (..., 3) -> world (..., 3), metres (inverse of world_to_camera)."""
        return (np.asarray(points_camera_m, dtype=np.float64) - self.t) @ self.R

    # ----- projection

    @property
    def opencv_model(self) -> bool:
        return self.distortion_model == "opencv"

    def project(self, points_camera_m: np.ndarray) -> np.ndarray:
        """Camera-frame points (..., 3), metres -> pixels (..., 2) with lens distortion.

        Meaningless for points at or behind z = 0 and far outside the image (the lens
        polynomial folds back there): use ``visible`` to decide what counts.
        """
        points = np.asarray(points_camera_m, dtype=np.float64)
        return _pixels(points, self._f, self._c, self.k, self.p, self.opencv_model, True)

    def project_linear(self, points_camera_m: np.ndarray) -> np.ndarray:
        """Camera-frame points (..., 3) -> pixels (..., 2), pinhole only (no distortion)."""
        points = np.asarray(points_camera_m, dtype=np.float64)
        return _pixels(points, self._f, self._c, self.k, self.p, False, False)

    def project_world(self, points_world_m: np.ndarray) -> np.ndarray:
        """World points (..., 3), metres -> pixels (..., 2) with distortion."""
        return self.project(self.world_to_camera(points_world_m))

    def project_torch(self, points_camera_m: torch.Tensor) -> torch.Tensor:
        """Torch version of ``project`` (any float dtype and device, differentiable)."""
        return project_torch(points_camera_m, self)

    @property
    def _f(self) -> np.ndarray:
        return np.array([self.fx, self.fy])

    @property
    def _c(self) -> np.ndarray:
        return np.array([self.cx, self.cy])

    def lens_monotonic(self, points_camera_m: np.ndarray) -> np.ndarray:
        """Bool (...,): the radial polynomial still grows with radius at these points.

        Past its turning point r * radial(r) folds back and far-away points land inside the
        image; such points must never count as visible.
        """
        points = np.asarray(points_camera_m, dtype=np.float64)
        with np.errstate(divide="ignore", invalid="ignore"):
            r2 = (points[..., 0] ** 2 + points[..., 1] ** 2) / points[..., 2] ** 2
        k1, k2, k3 = self.k
        # d/dr [r (1 + k1 r^2 + k2 r^4 + k3 r^6)]
        return 1 + 3 * k1 * r2 + 5 * k2 * r2**2 + 7 * k3 * r2**3 > 0

    def visible(self, points_camera_m: np.ndarray, margin_px: float = 0.0,
                near_m: float = 1e-3) -> np.ndarray:
        """Bool (...,): in front of the near plane and inside the image with the margin.

        Both the linear and the distorted projection must be inside, and the lens must be in
        its monotonic range: the distortion polynomial is only trustworthy in the image.
        """
        points = np.asarray(points_camera_m, dtype=np.float64)
        front = points[..., 2] > near_m
        safe = np.where(front[..., None], points, np.array([0.0, 0.0, 1.0]))
        ok = front & self._inside(self.project_linear(safe), margin_px)
        ok &= self.lens_monotonic(safe)
        return ok & self._inside(self.project(safe), margin_px)

    def _inside(self, pixels: np.ndarray, margin_px: float) -> np.ndarray:
        u, v = pixels[..., 0], pixels[..., 1]
        return ((u >= margin_px) & (u <= self.width - margin_px)
                & (v >= margin_px) & (v <= self.height - margin_px))

    # ----- 2D normalisation

    def normalize(self, pixels: np.ndarray) -> np.ndarray:
        """Pixels (..., 2) -> ``X / w * 2 - [1, h / w]`` (x in [-1, 1], aspect ratio kept)."""
        pixels = np.asarray(pixels, dtype=np.float64)
        return pixels / self.width * 2 - np.array([1.0, self.height / self.width])

    def denormalize(self, normalized: np.ndarray) -> np.ndarray:
        """Inverse of ``normalize``: ``(X_n + [1, h / w]) * w / 2`` -> pixels (..., 2)."""
        normalized = np.asarray(normalized, dtype=np.float64)
        return (normalized + np.array([1.0, self.height / self.width])) * self.width / 2

    # ----- plain data

    def to_dict(self) -> dict[str, Any]:
        """JSON/YAML-friendly dict of plain Python numbers and lists."""
        return {"name": self.name, "width": self.width, "height": self.height,
                "fx": self.fx, "fy": self.fy, "cx": self.cx, "cy": self.cy,
                "k": self.k.tolist(), "p": self.p.tolist(), "R": self.R.tolist(),
                "t": self.t.tolist(), "distortion_model": self.distortion_model}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Camera:
        """Inverse of ``to_dict``. Unknown keys are errors; k, p, distortion_model optional."""
        unknown = sorted(set(data) - set(_CAMERA_FIELDS))
        if unknown:
            raise ValueError(f"camera {data.get('name')!r}: unknown key(s) {unknown}; "
                             f"allowed: {', '.join(_CAMERA_FIELDS)}")
        values = {"k": np.zeros(3), "p": np.zeros(2), **data}
        return cls(**values)


def _vector(value: Any, n: int, field: str, name: str) -> np.ndarray:
    array = np.array(value, dtype=np.float64).reshape(-1)
    if array.shape != (n,) or not np.all(np.isfinite(array)):
        raise ValueError(f"camera {name!r}: {field} must hold {n} finite numbers, got {value!r}")
    return array


# --------------------------------------------------------------------------- batches


def stack_cameras(cameras: Sequence[Camera]) -> dict[str, np.ndarray]:
    """Parameters of N cameras as arrays with a leading camera axis.

    Keys: f (N, 2) and c (N, 2) pixels, k (N, 3), p (N, 2), R (N, 3, 3), t (N, 3) metres,
    width, height (N,) pixels, opencv (N,) bool. Index it (``{k: v[idx] ...}``) to give each
    item of a batch its own camera.
    """
    return {
        "f": np.array([[c.fx, c.fy] for c in cameras]),
        "c": np.array([[c.cx, c.cy] for c in cameras]),
        "k": np.stack([c.k for c in cameras]),
        "p": np.stack([c.p for c in cameras]),
        "R": np.stack([c.R for c in cameras]),
        "t": np.stack([c.t for c in cameras]),
        "width": np.array([c.width for c in cameras]),
        "height": np.array([c.height for c in cameras]),
        "opencv": np.array([c.opencv_model for c in cameras]),
    }


def _expand(value: Any, ndim: int) -> Any:
    """(N, d) -> (N, 1, ..., 1, d) so it broadcasts over points (N, ..., 3) of ndim dims."""
    shape = (value.shape[0],) + (1,) * (ndim - 2) + tuple(value.shape[1:])
    return value.reshape(shape)


def world_to_camera_batch(points_world_m: np.ndarray, params: Mapping[str, Any]) -> np.ndarray:
    """World points (N, ..., 3), metres, each item through its own camera -> (N, ..., 3)."""
    points = np.asarray(points_world_m, dtype=np.float64)
    rotation = _expand(np.asarray(params["R"]), points.ndim)
    return (rotation @ points[..., None])[..., 0] + _expand(np.asarray(params["t"]), points.ndim)


def project_batch(points_camera_m: np.ndarray, params: Mapping[str, Any]) -> np.ndarray:
    """Camera-frame points (N, ..., 3), item i through camera i of ``params`` -> (N, ..., 2)."""
    points = np.asarray(points_camera_m, dtype=np.float64)
    get = {key: _expand(np.asarray(params[key], dtype=np.float64), points.ndim)
           for key in ("f", "c", "k", "p")}
    opencv = _batch_mask(np.asarray(params["opencv"], dtype=bool), points.ndim)
    return _pixels(points, get["f"], get["c"], get["k"], get["p"], opencv, True)


def _batch_mask(mask: np.ndarray, ndim: int) -> Any:
    """A per-camera model flag (N,) as a bool when uniform, else a mask shaped like x."""
    if mask.all() or not mask.any():
        return bool(mask.all()) if mask.size else False
    return mask.reshape((mask.shape[0],) + (1,) * (ndim - 2))


def project_torch(points_camera_m: torch.Tensor,
                  camera: Camera | Mapping[str, Any]) -> torch.Tensor:
    """Torch projection with distortion, same formula as ``Camera.project``.

    points_camera_m: (..., 3) metres, camera frame, any float dtype and device.
    camera: a ``Camera`` (points of any shape), or a ``stack_cameras`` dict (NumPy arrays or
    tensors) whose leading axis N matches the points' (N, ..., 3), one camera per item.
    Returns pixels (..., 2) in the points' dtype and device; differentiable.
    """
    import torch

    like = {"dtype": points_camera_m.dtype, "device": points_camera_m.device}
    if isinstance(camera, Camera):
        f, c, k, p = (torch.as_tensor(v, **like) for v in (camera._f, camera._c, camera.k,
                                                            camera.p))
        return _pixels(points_camera_m, f, c, k, p, camera.opencv_model, True)
    ndim = points_camera_m.dim()
    f, c, k, p = (_expand(torch.as_tensor(camera[key], **like), ndim)
                  for key in ("f", "c", "k", "p"))
    mask = camera["opencv"]
    mask = mask.cpu().numpy() if isinstance(mask, torch.Tensor) else np.asarray(mask)
    opencv = _batch_mask(mask.astype(bool), ndim)
    if isinstance(opencv, np.ndarray):
        opencv = torch.as_tensor(opencv, device=points_camera_m.device)
    return _pixels(points_camera_m, f, c, k, p, opencv, True)


# --------------------------------------------------------------------------- region and rig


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
    """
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


# --------------------------------------------------------------------------- rig files

_RIG_KEYS = ("name", "description", "world", "region", "cameras")
_REGION_KEYS = ("x_m", "y_m")
_INTRINSIC_KEYS = ("name", "width", "height", "fx", "fy", "cx", "cy", "k", "p",
                   "distortion_model")
#: Accepted ways to give a camera's pose (exactly one per camera): its keys.
_POSE_FORMS = {
    "R": ("R", "t"),
    "quat_cam_to_world_wxyz": ("quat_cam_to_world_wxyz", "centre_m", "centre_mm"),
    "look_at_m": ("look_at_m", "up", "centre_m", "centre_mm"),
}
_POSE_KEYS = ("R", "t", "quat_cam_to_world_wxyz", "look_at_m", "up", "centre_m", "centre_mm")


def builtin_rigs() -> list[str]:
    """Names ``load_rig`` knows without a path (``mpi_inf_3dhp_train`` needs a file)."""
    folder = resources.files("mocap_pipeline") / "data" / "rigs"
    names = [p.name[:-5] for p in folder.iterdir() if p.name.endswith(".yaml")]
    return sorted(names + ["mpi_inf_3dhp_train"])


def load_rig(name_or_path: str | Path, *, calibration: str | Path | None = None) -> Rig:
    """Load a camera rig.

    name_or_path: ``"h36m"`` (28 subject-camera pairs ``S1/54138969`` ...), ``"mpi_inf_3dhp"``
    (test-set cameras), ``"mpi_inf_3dhp_train"`` (with ``calibration=`` a dataset
    ``camera.calibration`` file), a path to a ``.calibration`` file, or a rig YAML path.

    Rig YAML schema (unknown keys are errors naming the key and the file)::

        name: my_rig                     # optional, default: file stem
        description: free text           # optional
        world: free text                 # optional note on the world frame
        region: {x_m: [-1, 1], y_m: [-1.5, 1.5]}   # optional floor rectangle, metres
        cameras:
          - name: cam0
            width: 1920                  # pixels
            height: 1080
            fx: 1500.0                   # pixels
            fy: 1500.0
            cx: 960.0
            cy: 540.0
            k: [0, 0, 0]                 # optional radial k1..k3 (default zeros)
            p: [0, 0]                    # optional tangential p1, p2
            distortion_model: opencv     # optional: h36m (default) or opencv
            # pose, exactly one of:
            R: [[...], [...], [...]]     # world-to-camera rotation
            t: [x, y, z]                 #   metres, X_cam = R X_world + t
            # or: quat_cam_to_world_wxyz: [w, x, y, z] with centre_m or centre_mm
            # or: look_at_m: [x, y, z] with centre_m or centre_mm (optional up, default +z)

    The world is z-up, metres, floor z = 0. Without ``region`` one is derived
    (``derive_region``).
    """
    if calibration is not None or str(name_or_path) == "mpi_inf_3dhp_train":
        if calibration is None:
            raise ConfigError("rig 'mpi_inf_3dhp_train' needs calibration=<path to a "
                              "MPI-INF-3DHP camera.calibration file>")
        return _rig_from_calibration(Path(calibration), "mpi_inf_3dhp_train")
    path = Path(name_or_path)
    if path.suffix == ".calibration":
        return _rig_from_calibration(path, path.stem)
    if path.suffix in (".yaml", ".yml") or path.is_file():
        return _read_rig_yaml(path, path.read_text(encoding="utf-8") if path.is_file() else None)
    resource = resources.files("mocap_pipeline") / "data" / "rigs" / f"{name_or_path}.yaml"
    if not resource.is_file():
        raise ConfigError(f"unknown rig {str(name_or_path)!r}: not a file and not one of "
                          f"{', '.join(builtin_rigs())}")
    return _read_rig_yaml(Path(str(resource)), resource.read_text(encoding="utf-8"))


def _rig_from_calibration(path: Path, name: str) -> Rig:
    cameras = read_3dhp_calibration(path)
    return Rig(name=name, cameras=cameras, region=derive_region(cameras), region_derived=True)


def _read_rig_yaml(path: Path, text: str | None) -> Rig:
    if text is None:
        raise ConfigError(f"{path}: rig file not found")
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as error:
        raise ConfigError(f"{path}: not valid YAML ({error})") from None
    return rig_from_dict(data, source=str(path))


def rig_from_dict(data: Any, source: str = "<rig>", name: str | None = None) -> Rig:
    """Build a ``Rig`` from a dict in the rig YAML schema (see ``load_rig``)."""
    if not isinstance(data, Mapping):
        raise ConfigError(f"{source}: a rig file must be a mapping with a `cameras` list")
    _check_keys(data, _RIG_KEYS, source, "rig")
    entries = data.get("cameras")
    if not isinstance(entries, list) or not entries:
        raise ConfigError(f"{source}: `cameras` must be a non-empty list")
    cameras = [_camera_from_entry(entry, i, source) for i, entry in enumerate(entries)]
    names = [c.name for c in cameras]
    duplicates = sorted({n for n in names if names.count(n) > 1})
    if duplicates:
        raise ConfigError(f"{source}: duplicate camera names {duplicates}")
    rig_name = str(data.get("name") or name or Path(source).stem)
    if data.get("region") is None:
        return Rig(rig_name, cameras, derive_region(cameras), region_derived=True)
    return Rig(rig_name, cameras, _region_from_entry(data["region"], source))


def _check_keys(data: Mapping[str, Any], allowed: Sequence[str], source: str, where: str) -> None:
    for key in data:
        if key not in allowed:
            raise ConfigError(f"{source}: {where}: unknown key {key!r} "
                              f"(allowed: {', '.join(allowed)})")


def _region_from_entry(entry: Any, source: str) -> Region:
    if not isinstance(entry, Mapping):
        raise ConfigError(f"{source}: region must be a mapping {{x_m: [min, max], y_m: [...]}}")
    _check_keys(entry, _REGION_KEYS, source, "region")
    missing = [key for key in _REGION_KEYS if key not in entry]
    if missing:
        raise ConfigError(f"{source}: region: missing {missing}")
    try:
        return Region(x_m=entry["x_m"], y_m=entry["y_m"])
    except (TypeError, ValueError) as error:
        raise ConfigError(f"{source}: region: {error}") from None


def _camera_from_entry(entry: Any, index: int, source: str) -> Camera:
    where = f"cameras[{index}]"
    if not isinstance(entry, Mapping):
        raise ConfigError(f"{source}: {where} must be a mapping")
    where = f"{where} ({entry.get('name', '?')})"
    _check_keys(entry, _INTRINSIC_KEYS + _POSE_KEYS, source, where)
    missing = [key for key in ("name", "width", "height", "fx", "fy", "cx", "cy")
               if key not in entry]
    if missing:
        raise ConfigError(f"{source}: {where}: missing {missing}")
    try:
        rotation, translation = _pose_from_entry(entry, source, where)
        values = {key: entry[key] for key in _INTRINSIC_KEYS if key in entry}
        return Camera.from_dict({**values, "R": rotation, "t": translation})
    except (TypeError, ValueError) as error:
        raise ConfigError(f"{source}: {where}: {error}") from None


def _pose_from_entry(entry: Mapping[str, Any], source: str,
                     where: str) -> tuple[np.ndarray, np.ndarray]:
    """(R world-to-camera (3, 3), t metres (3,)) from any accepted pose form."""
    given = [form for form in _POSE_FORMS if form in entry]
    if len(given) != 1:
        raise ConfigError(f"{source}: {where}: give exactly one pose: R + t, "
                          "quat_cam_to_world_wxyz + centre_m/centre_mm, or look_at_m + "
                          f"centre_m/centre_mm (found {given or 'none'})")
    form = given[0]
    stray = [key for key in _POSE_KEYS if key in entry and key not in _POSE_FORMS[form]]
    if stray:
        raise ConfigError(f"{source}: {where}: {stray} cannot be combined with {form}")
    if form == "R":
        if "t" not in entry:
            raise ConfigError(f"{source}: {where}: R given without t (metres)")
        rotation = np.asarray(entry["R"], dtype=np.float64)
        if (rotation.shape == (3, 3) and np.linalg.det(rotation) > 0
                and np.abs(rotation @ rotation.T - np.eye(3)).max() < 1e-3):
            # Hand-written rotations carry a few digits: snap them instead of failing
            # (never a reflection, det < 0, which would mirror the world).
            rotation = nearest_rotation(rotation)
        return rotation, np.asarray(entry["t"], dtype=np.float64)
    centre = _centre_from_entry(entry, source, where)
    if form == "quat_cam_to_world_wxyz":
        # The quaternion rotates camera coordinates into the world, so R (world-to-camera)
        # is its transpose; X_cam = R (X - C) gives t = -R C.
        rotation = quat_wxyz_to_matrix(entry[form]).T
    else:
        up = np.asarray(entry.get("up", _WORLD_UP), dtype=np.float64)
        rotation = look_at_rotation(centre, np.asarray(entry[form], dtype=np.float64), up)
    return rotation, -rotation @ centre


def _centre_from_entry(entry: Mapping[str, Any], source: str, where: str) -> np.ndarray:
    keys = [key for key in ("centre_m", "centre_mm") if key in entry]
    if len(keys) != 1:
        raise ConfigError(f"{source}: {where}: give exactly one of centre_m, centre_mm")
    scale = 1.0 if keys[0] == "centre_m" else 1e-3
    centre = np.asarray(entry[keys[0]], dtype=np.float64).reshape(-1) * scale
    if centre.shape != (3,):
        raise ConfigError(f"{source}: {where}: {keys[0]} must hold 3 numbers")
    return centre


# --------------------------------------------------------------------------- MPI-INF-3DHP

_3DHP_HEADER = "Skeletool Camera Calibration File V1.0"
_3DHP_KEYS = {"sensor": 2, "size": 2, "animated": 1, "intrinsic": 16, "extrinsic": 16,
              "radial": None}


def read_3dhp_calibration(path: str | Path, *, z_up: bool = True) -> list[Camera]:
    """Cameras of an MPI-INF-3DHP ``camera.calibration`` file (Skeletool V1.0).

    Per camera: ``name``, ``sensor`` (mm, unused), ``size`` (w h px), ``animated`` (must be
    0), ``intrinsic`` (16 numbers, 4x4 row-major K), ``extrinsic`` (16 numbers, 4x4
    world-to-camera, translation in mm), ``radial`` (k1 [k2 [k3]], or 0). Any whitespace
    separates fields. The extrinsic rotation is snapped to the nearest rotation (the file
    rounds it), translation mm -> m. z_up: express the cameras in our z-up world (the
    dataset's world is y-up; see ``Y_UP_TO_Z_UP``); False keeps the dataset's axes.
    Errors (BadInput) name the file and line.
    """
    path = Path(path)
    try:
        lines = path.read_text(encoding="utf-8", errors="replace").splitlines()
    except OSError as error:
        raise BadInput(f"{path}: cannot read calibration file ({error.strerror})") from None
    blocks = _3dhp_blocks(path, lines)
    if not blocks:
        raise BadInput(f"{path}: no cameras (no `name` lines) in the calibration file")
    return [_3dhp_camera(path, block, z_up) for block in blocks]


def _3dhp_blocks(path: Path, lines: list[str]) -> list[dict[str, Any]]:
    """Group ``key values`` lines into one dict per camera; values keep their line numbers."""
    blocks: list[dict[str, Any]] = []
    header_seen = False
    for number, raw in enumerate(lines, start=1):
        line = raw.strip()
        if not line:
            continue
        if not header_seen:
            if " ".join(line.split()) != _3DHP_HEADER:
                raise BadInput(f"{path}:{number}: expected the header {_3DHP_HEADER!r}, "
                               f"got {line[:60]!r}")
            header_seen = True
            continue
        key, *fields = line.split()
        if key == "name":
            if not fields:
                raise BadInput(f"{path}:{number}: `name` without a camera name")
            blocks.append({"name": (" ".join(fields), number)})
        elif key in _3DHP_KEYS:
            if not blocks:
                raise BadInput(f"{path}:{number}: `{key}` before the first `name` line")
            if key in blocks[-1]:
                raise BadInput(f"{path}:{number}: `{key}` given twice for one camera")
            blocks[-1][key] = (_3dhp_numbers(path, number, key, fields), number)
        else:
            raise BadInput(f"{path}:{number}: unknown key {key!r} (expected name, "
                           f"{', '.join(_3DHP_KEYS)})")
    if not header_seen:
        raise BadInput(f"{path}: empty file; expected the header {_3DHP_HEADER!r}")
    return blocks


def _3dhp_numbers(path: Path, number: int, key: str, fields: list[str]) -> np.ndarray:
    try:
        values = np.array([float(f) for f in fields])
    except ValueError:
        raise BadInput(f"{path}:{number}: `{key}` holds a non-number in {fields}") from None
    expected = _3DHP_KEYS[key]
    count_ok = len(values) == expected if expected else 1 <= len(values) <= 3
    if not count_ok or not np.all(np.isfinite(values)):
        wanted = expected if expected else "1 to 3"
        raise BadInput(f"{path}:{number}: `{key}` needs {wanted} finite numbers, "
                       f"got {len(values)}")
    return values


def _3dhp_camera(path: Path, block: dict[str, Any], z_up: bool) -> Camera:
    name, line = block["name"]
    for key in ("size", "intrinsic", "extrinsic"):
        if key not in block:
            raise BadInput(f"{path}:{line}: camera {name!r} has no `{key}` line")
    if "animated" in block and block["animated"][0][0] != 0:
        raise BadInput(f"{path}:{block['animated'][1]}: camera {name!r} is animated; only "
                       "static cameras (animated 0) are supported")
    k_matrix = block["intrinsic"][0].reshape(4, 4)
    extrinsic, e_line = block["extrinsic"][0].reshape(4, 4), block["extrinsic"][1]
    if abs(np.linalg.det(extrinsic[:3, :3]) - 1) > 1e-2:
        raise BadInput(f"{path}:{e_line}: camera {name!r}: extrinsic 3x3 block is not a "
                       "rotation (det != 1)")
    rotation = nearest_rotation(extrinsic[:3, :3])
    if z_up:
        # X_cam = R X_yup + t and X_yup = M^T X_zup  =>  R_zup = R M^T.
        rotation = rotation @ Y_UP_TO_Z_UP.T
    radial = block.get("radial", (np.zeros(1), 0))[0]
    width, height = block["size"][0]
    try:
        return Camera(name=name, width=int(width), height=int(height),
                      fx=k_matrix[0, 0], fy=k_matrix[1, 1], cx=k_matrix[0, 2],
                      cy=k_matrix[1, 2], k=np.pad(radial, (0, 3 - len(radial))),
                      p=np.zeros(2), R=rotation, t=extrinsic[:3, 3] / 1000.0,
                      distortion_model="opencv")
    except ValueError as error:
        raise BadInput(f"{path}:{line}: {error}") from None
