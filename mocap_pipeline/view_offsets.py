"""Floor offsets that keep a turned clip in one camera's view: a convex polygon.

A clip turned by its yaw, points Rz P (world metres, z-up), is moved on the floor by
o = (ox, oy): X = Rz P + (o, 0). In the camera frame X_cam = (R Rz P + t) + G o with
G = R[:, :2], the same G for every point. So each bound that is linear in X_cam is a half-plane in o
whose normal does not depend on the point, and only the tightest point of each family
counts:

- depth: z >= near_m for every joint; lo <= z_root <= hi for the root joint;
- pinhole image bounds with margin m: u = fx x / z + cx >= m is, for z > 0,
  x - k z >= 0 with k = (m - cx) / fx; likewise u <= W - m, v >= m, v <= H - m.

The offsets that keep every point of every frame in the pinhole image and in the depth
range are therefore the intersection of seven half-planes: a convex polygon with at most
seven sides, found by clipping a large square. Lens distortion is not linear: callers
check the placed clip exactly (``Camera.visible``) afterwards.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .cameras import Camera

#: half side (m) of the square the polygon is clipped from: farther than any placement
_FAR_M = 1.0e4


@dataclass(frozen=True)
class ViewBounds:
    """What must hold in the image: margin_px from the border, every joint deeper than
    near_m, the root's depth in [min_root_m, max_root_m] (metres, camera z)."""

    margin_px: float
    near_m: float
    min_root_m: float
    max_root_m: float


def half_planes(points_m: np.ndarray, turns: np.ndarray, root_joint: int, camera: Camera,
                bounds: ViewBounds) -> tuple[np.ndarray, np.ndarray]:
    """Half-planes ``a . o <= b`` on the floor offset o (2,) metres, per turn.

    points_m: (T, J, 3) world metres, the clip before its turn; turns: (Y, 3, 3) rotations
    about world z (candidate yaws). Returns normals (7, 2), shared by all turns, and
    b (Y, 7) metres. Rows: near plane, root depth min, root depth max, image left, right,
    top, bottom.
    """
    kx = ((bounds.margin_px - camera.cx) / camera.fx,
          (camera.width - bounds.margin_px - camera.cx) / camera.fx)
    ky = ((bounds.margin_px - camera.cy) / camera.fy,
          (camera.height - bounds.margin_px - camera.cy) / camera.fy)
    # row k reads alpha_k . X_cam + beta_k >= 0 (a linear bound in the camera frame)
    alpha = np.array([[0, 0, 1], [0, 0, 1], [0, 0, -1], [1, 0, -kx[0]], [-1, 0, kx[1]],
                      [0, 1, -ky[0]], [0, -1, ky[1]]], dtype=np.float64)
    beta = np.array([-bounds.near_m, -bounds.min_root_m, bounds.max_root_m, 0, 0, 0, 0])
    # X_cam = R turn P + t + G o, G = R[:, :2]: alpha . X_cam = (turn^T R^T alpha) . P + ...
    weights = np.einsum("yba,cb,kc->yka", turns, camera.R, alpha)        # (Y, 7, 3)
    const = alpha @ camera.t + beta                                         # (7,)
    flat = points_m.reshape(-1, 3)
    every = (flat @ weights.reshape(-1, 3).T).reshape(len(flat), *weights.shape[:2])
    root = points_m[:, root_joint] @ weights[:, 1:3].reshape(-1, 3).T
    b = np.concatenate([every.min(0)[:, :1], root.min(0).reshape(-1, 2),
                        every.min(0)[:, 3:]], axis=1) + const
    normals = -(alpha @ camera.R[:, :2])                                   # (7, 2)
    return normals, b


def depth_feasible(b: np.ndarray) -> np.ndarray:
    """Bool (...,): the three depth rows of ``half_planes`` (parallel normals) leave a
    non-empty strip; a cheap first test before ``polygon``."""
    return b[..., 2] + np.minimum(b[..., 0], b[..., 1]) >= 0


def polygon(normals: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Vertices (V, 2) of {o : normals @ o <= b} (counter-clockwise), (0, 2) when empty.

    normals (K, 2), b (K,). Clips a square of half side 10 km one half-plane at a time
    (Sutherland-Hodgman on a convex polygon).
    """
    poly = np.array([[-_FAR_M, -_FAR_M], [_FAR_M, -_FAR_M], [_FAR_M, _FAR_M],
                     [-_FAR_M, _FAR_M]])
    for a, limit in zip(normals, b, strict=True):
        if len(poly) == 0:
            break
        poly = _clip(poly, a, float(limit))
    return poly


def _clip(poly: np.ndarray, a: np.ndarray, limit: float) -> np.ndarray:
    """The part of a convex polygon (V, 2) where a . o <= limit."""
    side = poly @ a - limit                                # <= 0: inside
    out = []
    for i in range(len(poly)):
        j = (i + 1) % len(poly)
        if side[i] <= 0:
            out.append(poly[i])
        if (side[i] < 0 < side[j]) or (side[j] < 0 < side[i]):
            w = side[i] / (side[i] - side[j])
            out.append(poly[i] + w * (poly[j] - poly[i]))
    return np.array(out).reshape(-1, 2)


def area(poly: np.ndarray) -> float:
    """Area (m^2) of a convex polygon (V, 2) (shoelace formula); 0 for fewer than 3."""
    if len(poly) < 3:
        return 0.0
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


def sample(poly: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A point (2,) drawn uniformly from a convex polygon (V >= 3, area > 0)."""
    fan = [(poly[0], poly[i], poly[i + 1]) for i in range(1, len(poly) - 1)]
    weights = np.array([area(np.array(tri)) for tri in fan])
    a, b, c = fan[int(rng.choice(len(fan), p=weights / weights.sum()))]
    r1, r2 = rng.uniform(size=2)
    if r1 + r2 > 1.0:                                      # fold into the triangle
        r1, r2 = 1.0 - r1, 1.0 - r2
    return a + r1 * (b - a) + r2 * (c - a)
