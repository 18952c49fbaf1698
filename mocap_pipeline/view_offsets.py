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

Whether a clip fits is asked thousands of times per sequence, so ``InradiusBounds``
answers it for many yaws at once, with the answer of ``polygon`` (the reference, which
also gives the vertices an offset is drawn from) wherever it is clear by a micrometre,
and "undecided" elsewhere (the caller then asks ``polygon``).
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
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
    alpha, beta = _camera_rows(camera, bounds)
    # X_cam = R turn P + t + G o, G = R[:, :2]: alpha . X_cam = (turn^T R^T alpha) . P + ...
    weights = np.einsum("yba,cb,kc->yka", turns, camera.R, alpha)        # (Y, 7, 3)
    const = alpha @ camera.t + beta                                         # (7,)
    flat = points_m.reshape(-1, 3)
    every = column_min(flat @ weights.reshape(-1, 3).T).reshape(weights.shape[:2])
    root = column_min(points_m[:, root_joint] @ weights[:, 1:3].reshape(-1, 3).T)
    b = np.concatenate([every[:, :1], root.reshape(-1, 2), every[:, 3:]], axis=1) + const
    normals = -(alpha @ camera.R[:, :2])                                   # (7, 2)
    return normals, b


def column_min(values: np.ndarray) -> np.ndarray:
    """``values.min(axis=0)`` of a (N, M) array (N >= 1), by halving: the minimum is
    exact in any order, and NumPy's own reduction over the first axis of a narrow array
    runs row by row, several times slower."""
    while len(values) > 1:
        half = len(values) // 2
        folded = np.minimum(values[:half], values[half:2 * half])
        if len(values) % 2:
            folded[0] = np.minimum(folded[0], values[-1])
        values = folded
    return values[0]


def _camera_rows(camera: Camera, bounds: ViewBounds) -> tuple[np.ndarray, np.ndarray]:
    """The seven bounds as ``alpha_k . X_cam + beta_k >= 0``: alpha (7, 3), beta (7,)."""
    kx = ((bounds.margin_px - camera.cx) / camera.fx,
          (camera.width - bounds.margin_px - camera.cx) / camera.fx)
    ky = ((bounds.margin_px - camera.cy) / camera.fy,
          (camera.height - bounds.margin_px - camera.cy) / camera.fy)
    alpha = np.array([[0, 0, 1], [0, 0, 1], [0, 0, -1], [1, 0, -kx[0]], [-1, 0, kx[1]],
                      [0, 1, -ky[0]], [0, -1, ky[1]]], dtype=np.float64)
    beta = np.array([-bounds.near_m, -bounds.min_root_m, bounds.max_root_m, 0, 0, 0, 0])
    return alpha, beta


class CameraTables:
    """The fit test's view of several cameras under one ViewBounds, computed once: b of
    many yaws per camera in one pass (to rounding, not bit for bit ``half_planes``), and
    the ``InradiusBounds`` of every camera stacked for upper bounds on all at once.

    Parameters
    ----------
    cameras : sequence of C Camera
    bounds : ViewBounds, the margin, near plane and root depth range
    """

    def __init__(self, cameras: Sequence[Camera], bounds: ViewBounds) -> None:
        self.cameras = list(cameras)
        rows = [_camera_rows(camera, bounds) for camera in self.cameras]
        self._ra = np.stack([alpha @ cam.R for (alpha, _), cam in zip(rows, self.cameras,
                                                                      strict=True)])
        self._const = np.stack([alpha @ cam.t + beta for (alpha, beta), cam
                                in zip(rows, self.cameras, strict=True)])   # (C, 7)
        #: (C, 7, 2), as ``half_planes`` computes them (bit for bit)
        self.normals = np.stack([-(alpha @ cam.R[:, :2]) for (alpha, _), cam
                                 in zip(rows, self.cameras, strict=True)])
        #: (C, 2) the optical axes on the floor (x, y of the camera's +z in the world)
        self.axes_xy = np.stack([cam.axis_world[:2] for cam in self.cameras])
        self.bounds = [inradius_bounds(n) for n in self.normals]
        self._scale = np.stack([ib.scale for ib in self.bounds])             # (C, 6)
        self._usable = np.array([ib.usable for ib in self.bounds])
        width = max(ib.dual.shape[1] for ib in self.bounds)
        # pad with copies of a column: the minimum over columns is unchanged
        self._dual = np.stack([np.pad(ib.dual, ((0, 0), (0, width - ib.dual.shape[1])),
                                      mode="edge") for ib in self.bounds])   # (C, 10, P)
        self._dual_slack = np.stack([np.pad(ib.dual_slack, (0, width - len(ib.dual_slack)),
                                            mode="edge") for ib in self.bounds])  # (C, P)
        #: the rows turned by a yaw: cos * [0] + sin * [1] + [2] (row @ turn written out),
        #: (3, C, 5, 3) for the rows that bound every point, (3, C, 2, 3) for the root's
        x, y, z = (self._ra[..., i] for i in range(3))
        zero = np.zeros_like(x)
        parts = np.stack([np.stack([x, y, zero], -1), np.stack([y, -x, zero], -1),
                          np.stack([zero, zero, z], -1)])
        self._every_parts, self._root_parts = parts[:, :, _ALL_POINT_ROWS], parts[:, :, 1:3]

    def b(self, points_m: np.ndarray, yaws_rad: np.ndarray, root_joint: int,
          which: np.ndarray | None = None) -> np.ndarray:
        """b (C', Y, 7) metres of ``half_planes`` for cameras ``which`` (C',) (default all)
        and their yaws (C', Y) rad; points_m (T, J, 3) world metres, the clip unturned."""
        which = np.arange(len(self.cameras)) if which is None else np.asarray(which)
        cos = np.cos(yaws_rad)[..., None, None]                             # (C', Y, 1, 1)
        sin = np.sin(yaws_rad)[..., None, None]
        shape = yaws_rad.shape
        # turn^T R^T alpha_k of every row k: the functionals on the unturned points
        every = _least_products(_turned(self._every_parts, which, cos, sin),
                                points_m.reshape(-1, 3)).reshape(*shape, 5)
        root = _least_products(_turned(self._root_parts, which, cos, sin),
                               points_m[:, root_joint]).reshape(*shape, 2)
        return np.concatenate([every[..., :1], root, every[..., 1:]], axis=-1) \
            + self._const[which][:, None]

    def b_stacked(self, points_m: np.ndarray, yaws_rad: np.ndarray,
                  root_joint: int) -> np.ndarray:
        """``b`` of the first camera for L clips at once: points_m (L, T, J, 3), their
        yaws (L, Y) rad -> b (L, Y, 7) metres."""
        cos, sin = np.cos(yaws_rad), np.sin(yaws_rad)
        turns = np.zeros((*yaws_rad.shape, 3, 3))
        turns[..., 0, 0], turns[..., 0, 1], turns[..., 1, 0] = cos, -sin, sin
        turns[..., 1, 1], turns[..., 2, 2] = cos, 1.0
        weights = self._ra[0] @ turns                                      # (L, Y, 7, 3)
        count = len(points_m)
        flat = points_m.reshape(count, -1, 3).transpose(0, 2, 1)           # (L, 3, T J)
        every = (weights[:, :, _ALL_POINT_ROWS].reshape(count, -1, 3) @ flat).min(axis=2)
        root = (weights[:, :, 1:3].reshape(count, -1, 3)
                @ points_m[:, :, root_joint].transpose(0, 2, 1)).min(axis=2)
        shape = weights.shape[:2]
        every, root = every.reshape(*shape, -1), root.reshape(*shape, 2)
        return np.concatenate([every[..., :1], root, every[..., 1:]], axis=-1) + self._const[0]

    def upper_m(self, b: np.ndarray, which: np.ndarray | None = None) -> np.ndarray:
        """(C', Y) upper bounds on the inradius (m) for b (C', Y, 7) of cameras ``which``
        (default all; +inf where a camera's normals are unusable: nothing ruled out)."""
        which = np.arange(len(self.cameras)) if which is None else np.asarray(which)
        b_hat = _b_hat(b, self._scale[which][:, None])
        upper = (b_hat @ self._dual[which] + self._dual_slack[which][:, None]).min(axis=-1)
        return np.where(self._usable[which][:, None], upper, np.inf)


def _turned(parts: np.ndarray, which: np.ndarray, cos: np.ndarray,
            sin: np.ndarray) -> np.ndarray:
    """(C' Y R, 3) rows of cameras which (C',) turned by the yaws whose cos and sin are
    (C', Y, 1, 1); parts (3, C, R, 3) from ``CameraTables``."""
    turned = cos * parts[0, which][:, None] + sin * parts[1, which][:, None] \
        + parts[2, which][:, None]
    return turned.reshape(-1, 3)


def _least_products(functionals: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(F,) least value over points (P, 3) of each functional (F, 3), to rounding: the
    products laid out so that NumPy's minimum runs along long contiguous rows."""
    if 8 * len(points) < len(functionals):
        return (points @ functionals.T).min(axis=0)
    return (functionals @ points.T).min(axis=1)


def camera_tables(cameras: Sequence[Camera], bounds: ViewBounds) -> CameraTables:
    """``CameraTables`` of cameras under bounds, built once per distinct cameras and
    bounds in this process (keyed by their numbers, not their identity)."""
    key = (bounds, tuple((c.name, c.width, c.height, c.fx, c.fy, c.cx, c.cy, c.R.tobytes(),
                          c.t.tobytes()) for c in cameras))
    tables = _TABLES.get(key)
    if tables is None:
        if len(_TABLES) >= 64:
            _TABLES.clear()
        tables = _TABLES[key] = CameraTables(cameras, bounds)
    return tables


_TABLES: dict = {}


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
    """The part of a convex polygon (V, 2) where a . o <= limit.

    Bit for bit ``_clip_reference``: the same side values (one NumPy product), then the
    same float operations on Python floats instead of NumPy scalars (both IEEE doubles).
    """
    side = (poly @ a - limit).tolist()                     # <= 0: inside
    xy = poly.tolist()
    count = len(xy)
    out = []
    for i in range(count):
        j = (i + 1) % count
        s_i, s_j = side[i], side[j]
        if s_i <= 0:
            out.append(xy[i])
        if (s_i < 0 < s_j) or (s_j < 0 < s_i):
            w = s_i / (s_i - s_j)
            (x_i, y_i), (x_j, y_j) = xy[i], xy[j]
            out.append([x_i + w * (x_j - x_i), y_i + w * (y_j - y_i)])
    return np.array(out, dtype=np.float64).reshape(-1, 2)


def _clip_reference(poly: np.ndarray, a: np.ndarray, limit: float) -> np.ndarray:
    """``_clip`` on NumPy rows (the form it had first)."""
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


#: rows of ``half_planes`` that bound every joint (the others bound the root only)
_ALL_POINT_ROWS = [0, 3, 4, 5, 6]
#: how clear (m) a fit decision must be for ``InradiusBounds.decisions`` to take it
#: without the reference: far above the rounding of either (about 1e-11 m on the square)
CLEAR_M = 1.0e-6
#: ``InradiusBounds.decisions`` values
FITS, DOES_NOT_FIT, UNDECIDED = 1, 0, -1
#: farthest (m) from the origin a point of the clipped square can be, with room to spare
_REACH_M = 1.5 * _FAR_M
#: the square's sides as unit normals: o_x <= _FAR_M, -o_x <= _FAR_M, ...
_SQUARE = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])


class InradiusBounds:
    """Bounds on the inradius of ``{o in the square : normals @ o <= b}`` (the polygon of
    ``polygon``), for one set of normals (one camera and margin) and many b at once.

    The inradius r* = max over o of min_k (b_k - a_k . o) / |a_k| (negative: how far the
    half-planes must move out to meet) is a 3-variable linear programme. Every
    non-negative combination lambda (sum 1) of the unit normals bounds it from above:
    r* <= lambda . b_hat + |sum lambda_k a_hat_k| _REACH_M (weak duality); every point o
    bounds it from below by its own slack. The candidates are the programme's vertices:
    the pairs and triples of constraints whose unit normals can cancel, and the points
    equidistant from three constraint lines. Both bounds are evaluated, not assumed,
    so a badly conditioned triple only loosens them.

    Parameters
    ----------
    normals : (7, 2) float, the rows of ``half_planes``; rows 0 and 1 are equal (both
        bound a depth from below) and are merged
    """

    def __init__(self, normals: np.ndarray) -> None:
        lengths = np.linalg.norm(normals, axis=1)
        #: a row whose normal is (nearly) zero is a constant test: left to the reference
        self.usable = bool(lengths.min() > 1e-6) and bool(np.all(normals[0] == normals[1]))
        lengths = np.maximum(lengths, 1e-6)
        self.scale = 1.0 / lengths[1:]                           # rows 1..6, row 0 merged
        self.unit = np.concatenate([normals[1:] / lengths[1:, None], _SQUARE])   # (10, 2)
        self.dual, self.dual_slack = _dual_candidates(self.unit)
        self._slack = _primal_slacks(self.unit)

    def upper_m(self, b: np.ndarray) -> np.ndarray:
        """(N,) upper bounds on the inradius (m) for b (N, 7) metres."""
        return (_b_hat(b, self.scale) @ self.dual + self.dual_slack).min(axis=1)

    def lower_m(self, b: np.ndarray) -> np.ndarray:
        """(N,) lower bounds on the inradius (m): the best candidate point's least slack."""
        slack = (_b_hat(b, self.scale) @ self._slack).reshape(len(b), -1, len(self.unit))
        return slack.min(axis=2).max(axis=1, initial=-np.inf)

    def decisions(self, b: np.ndarray) -> np.ndarray:
        """int8 (N,) for b (N, 7): FITS where the inradius is surely above CLEAR_M,
        DOES_NOT_FIT where surely below -CLEAR_M, UNDECIDED otherwise (and for unusable
        normals or non-finite b).

        Why these answers are the reference's (``len(polygon(normals, b)) >= 3 and
        depth_feasible(b)``): the reference clips in float, its vertices within about
        1e-11 m of the exact polygon's, so a polygon holding a disc of CLEAR_M gets at
        least three vertices and a depth strip wider than zero, and a polygon that
        stays empty when every side moves out by CLEAR_M gets none.
        """
        out = np.full(len(b), UNDECIDED, dtype=np.int8)
        if not self.usable:
            return out
        finite = np.isfinite(b).all(axis=1)
        out[finite & (self.upper_m(b) < -CLEAR_M)] = DOES_NOT_FIT
        ask = np.flatnonzero(finite & (out == UNDECIDED))
        if len(ask):
            out[ask[self.lower_m(b[ask]) > CLEAR_M]] = FITS
        return out


def _b_hat(b: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """(..., 10) distances (m) from b (..., 7): the merged depth row (rows 0 and 1 share
    their normal), rows 2..6, each over its normal's length (scale (..., 6)), then the
    square's four sides."""
    rows = np.concatenate([np.minimum(b[..., :1], b[..., 1:2]), b[..., 2:]], axis=-1)
    return np.concatenate([rows * scale, np.full((*b.shape[:-1], 4), _FAR_M)], axis=-1)


@functools.lru_cache(maxsize=512)
def _cached_bounds(normals_bytes: bytes) -> InradiusBounds:
    return InradiusBounds(np.frombuffer(normals_bytes).reshape(7, 2))


def inradius_bounds(normals: np.ndarray) -> InradiusBounds:
    """``InradiusBounds`` of normals (7, 2), built once per distinct normals (a camera
    and margin) in this process."""
    return _cached_bounds(np.ascontiguousarray(normals, dtype=np.float64).tobytes())


def _dual_candidates(unit: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Combinations lambda (K, P) of the unit normals (K, 2) (non-negative, sum 1) that
    (nearly) cancel, and the slack term (P,) each adds to its upper bound."""
    columns = []
    k = len(unit)
    for i in range(k):
        for j in range(i + 1, k):
            if unit[i] @ unit[j] < 0:  # a strip between (nearly) opposite sides
                columns.append({i: 0.5, j: 0.5})
            for m in range(j + 1, k):
                weights = np.array([_cross(unit[j], unit[m]), _cross(unit[m], unit[i]),
                                    _cross(unit[i], unit[j])])
                total = weights.sum()
                if abs(total) > 1e-12 and np.all(weights / total >= 0):
                    columns.append(dict(zip((i, j, m), weights / total, strict=True)))
    lam = np.zeros((k, len(columns)))
    for p, column in enumerate(columns):
        for row, weight in column.items():
            lam[row, p] = weight
    return lam, np.linalg.norm(unit.T @ lam, axis=0) * _REACH_M


def _primal_slacks(unit: np.ndarray) -> np.ndarray:
    """The linear map (K, T K) from b_hat (K,) to the slacks b_hat_k - a_hat_k . o_t of
    every constraint k at every candidate point o_t: the point at equal distance from
    the lines of a triple of constraints whose normals can cancel, o_t = the first two
    rows of inverse([a_hat_i, 1] rows) @ b_hat[triple]."""
    triples, inverses = _primal_candidates(unit)
    k = len(unit)
    to_point = np.zeros((len(triples), k, 2))                   # o_t = b_hat @ to_point[t]
    for t, (rows, inverse) in enumerate(zip(triples, inverses, strict=True)):
        to_point[t, rows] = inverse[:2].T
    slack = np.eye(k)[None] - to_point @ unit.T                  # (T, K, K): b_hat -> slack
    return slack.transpose(1, 0, 2).reshape(k, -1)


def _primal_candidates(unit: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Triples (T, 3) of constraint rows whose normals can cancel, and per triple the
    inverse (T, 3, 3) of [a_hat_i, 1] rows: (o, r) = inverse @ b_hat[triple] is the point
    at distance r from all three lines."""
    triples, inverses = [], []
    k = len(unit)
    for i in range(k):
        for j in range(i + 1, k):
            for m in range(j + 1, k):
                rows = np.concatenate([unit[[i, j, m]], np.ones((3, 1))], axis=1)
                weights = np.array([_cross(unit[j], unit[m]), _cross(unit[m], unit[i]),
                                    _cross(unit[i], unit[j])])
                total = weights.sum()
                if abs(np.linalg.det(rows)) > 1e-9 and abs(total) > 1e-12 \
                        and np.all(weights / total >= 0):
                    triples.append((i, j, m))
                    inverses.append(np.linalg.inv(rows))
    return np.array(triples, dtype=np.int64).reshape(-1, 3), \
        np.array(inverses).reshape(-1, 3, 3)


def _cross(u: np.ndarray, v: np.ndarray) -> float:
    return float(u[0] * v[1] - u[1] * v[0])


def area(poly: np.ndarray) -> float:
    """Area (m^2) of a convex polygon (V, 2) (shoelace formula); 0 for fewer than 3."""
    if len(poly) < 3:
        return 0.0
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


def sample(poly: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A point (2,) drawn uniformly from a convex polygon (V >= 3, area > 0)."""
    fan = poly[_fan_rows(len(poly))]                     # (V - 2, 3, 2) triangles
    weights = np.array([_triangle_area(tri) for tri in fan])
    a, b, c = fan[int(rng.choice(len(fan), p=weights / weights.sum()))]
    r1, r2 = rng.uniform(size=2)
    if r1 + r2 > 1.0:                                      # fold into the triangle
        r1, r2 = 1.0 - r1, 1.0 - r2
    return a + r1 * (b - a) + r2 * (c - a)


def sample_reference(poly: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """``sample`` one triangle array and ``area`` at a time (the form it had first)."""
    fan = [(poly[0], poly[i], poly[i + 1]) for i in range(1, len(poly) - 1)]
    weights = np.array([area(np.array(tri)) for tri in fan])
    a, b, c = fan[int(rng.choice(len(fan), p=weights / weights.sum()))]
    r1, r2 = rng.uniform(size=2)
    if r1 + r2 > 1.0:
        r1, r2 = 1.0 - r1, 1.0 - r2
    return a + r1 * (b - a) + r2 * (c - a)


@functools.lru_cache(maxsize=64)
def _fan_rows(count: int) -> np.ndarray:
    """(count - 2, 3) vertex rows of the fan of a convex polygon: (0, i, i + 1)."""
    i = np.arange(1, count - 1)
    return np.stack([np.zeros_like(i), i, i + 1], axis=1)


#: each vertex's successor in a triangle (``np.roll(..., -1)`` of three)
_NEXT = np.array([1, 2, 0])


def _triangle_area(tri: np.ndarray) -> float:
    """``area`` of a triangle (3, 2) (C order), bit for bit: the same two dot products."""
    x, y = tri[:, 0], tri[:, 1]
    return 0.5 * abs(float(np.dot(x, y[_NEXT]) - np.dot(y, x[_NEXT])))
