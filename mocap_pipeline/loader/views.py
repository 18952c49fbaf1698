"""Views drawn afresh for every window and pass, from the world joints a ``keep_world:
true`` corpus stores (as the authors draw one of the Human3.6M cameras per window).

A window's world joints (its M grid frames, z-up metres, as stored: already placed for the
stored view) are placed again by the pipeline's rule (``placement``): turned by a yaw about
the vertical line through the centre of the root's x-y bounding box, that centre moved to
a floor point, and accepted only when every joint of every grid frame is more than
``near_m`` in front of the camera and inside the image with ``margin_px`` to spare (with
and without lens distortion: ``Camera.visible``). Where the floor point may be follows
the corpus's ``placement.method``: ``region`` (inside the rig's region, the root path
within the region grown by ``root_slack_m``) or ``view`` (anywhere, with every frame's
root depth in [``min_root_depth_m``, ``max_root_depth_m``]; points are drawn in the
camera's field of view at those depths, not from the pipeline's exact offset polygons).
Each attempt draws a camera of the rig and a yaw, then ``candidates`` floor points checked
on a few frames; up to ``max_retries`` attempts. A window no attempt places keeps its stored view.

The draws are a pure function of (seed, epoch, sample index) (``windows.sample_words``),
so a batch and the samples one by one get the same views, and each epoch new ones. The
accepted placement is applied as ``placement.apply_placement`` does (its yaw matrix, one
window at a time in one matmul) and projected with the camera's own ``world_to_camera`` /
``project`` (what ``projection.project_view`` calls), so a view equals the pipeline's
projection of that placement (tested against ``project_view``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..cameras import Rig
from ..config import PlacementConfig
from ..convert import load_pipeline_rig
from ..errors import ConfigError
from ..placement import yaw_matrix
from .windows import sample_words, uniform

#: first random stream of the view draws (streams 1-3 are stride, phase and flip)
_FIRST_STREAM = 16


@dataclass
class Views:
    """Views of B windows. camera: (B,) int64 index into the rig's cameras, -1 where no
    placement was found (the stored view is used). yaw_rad: (B,) float64, about world +z.
    offset_m: (B, 3) float64 floor translation after the turn (z = 0)."""

    camera: np.ndarray
    yaw_rad: np.ndarray
    offset_m: np.ndarray

    @property
    def fresh(self) -> np.ndarray:
        """(B,) bool: windows with a view drawn afresh."""
        return self.camera >= 0


class FreshViews:
    """Draws and projects views for windows of world joints (see the module docstring).

    Parameters
    ----------
    rig : Rig, the corpus's rig (its cameras and floor region)
    settings : PlacementConfig, the corpus's placement settings; margin_px (pixels),
        near_m (m), root_slack_m (m) and max_retries (attempts per window) are used
    root : int, the root joint's index in J
    candidates : int, floor points tried per attempt (as the pipeline's placement)
    coarse_frames : int, grid frames the candidates are checked on before the full check
    method : str, the corpus's placement rule: "region" (floor points in the rig's region,
        the root within root_slack_m of it) or "view" (the root may leave the region)
    root_depth_m : (float, float), metres, the view rule's (min, max) root depth: floor
        points are drawn in the camera's field of view at these depths, and every frame's
        root depth must keep them
    """

    def __init__(self, rig: Rig, settings: PlacementConfig, root: int, candidates: int = 8,
                 coarse_frames: int = 8, method: str = "region",
                 root_depth_m: tuple[float, float] = (3.0, 10.0)) -> None:
        self.rig, self.settings, self.root = rig, settings, root
        self.candidates, self.coarse = candidates, coarse_frames
        self.method, self.root_depth_m = method, root_depth_m
        self.intrinsics = np.array([[c.fx, c.fy, c.cx, c.cy, c.width, c.height]
                                    for c in rig.cameras], np.float32)      # (C, 6)

    @classmethod
    def of_corpus(cls, folder: str | Path, manifest: dict, root: int) -> FreshViews:
        """The rig and placement settings a corpus was made with (its manifest's config);
        a rig that cannot be loaded any more is a ConfigError naming the manifest key."""
        config = manifest.get("config", {})
        where = Path(folder) / "manifest.json"
        try:
            rig = load_pipeline_rig(str(config.get("rig", "")))
        except (ConfigError, OSError, ValueError, KeyError) as error:
            raise ConfigError(f"{where}: key 'config.rig' = {config.get('rig')!r}: the "
                              f"corpus's rig cannot be loaded ({error}); make that rig file "
                              "available at this path, or use the stored views") from None
        placement = config.get("placement", {})
        defaults = PlacementConfig()
        settings = PlacementConfig(**{key: placement.get(key, getattr(defaults, key))
                                      for key in ("margin_px", "near_m", "max_retries",
                                                  "root_slack_m")})
        method = str(placement.get("method", "region"))
        if method not in ("region", "view"):
            raise ConfigError(f"{where}: key 'config.placement.method' = {method!r}: views "
                              "can be drawn afresh for the 'region' and 'view' rules only")
        depth = (float(placement.get("min_root_depth_m", 3.0)),
                 float(placement.get("max_root_depth_m", 10.0)))
        return cls(rig, settings, root, method=method, root_depth_m=depth)

    # ------------------------------------------------------------------ drawing

    def draw(self, world_m: np.ndarray, seed: int, epoch: int, index: np.ndarray) -> Views:
        """Views of windows ``world_m`` (B, M, J, 3) float64 world metres (z-up) of sample
        indices ``index`` (B,) in epoch ``epoch``."""
        b = len(world_m)
        views = Views(np.full(b, -1, np.int64), np.zeros(b), np.zeros((b, 3)))
        root_xy = world_m[:, :, self.root, :2]
        pivot = (root_xy.min(1) + root_xy.max(1)) / 2                        # (B, 2)
        relative = world_m - np.concatenate([pivot, np.zeros((b, 1))], 1)[:, None, None]
        coarse = relative[:, _spread(world_m.shape[1], self.coarse)]         # (B, C, J, 3)
        pending = np.arange(b)
        for attempt in range(self.settings.max_retries):
            if not len(pending):
                break
            found = self._attempt(world_m, pivot, relative, coarse, pending, attempt,
                                  seed, epoch, index)
            for k, (cam, yaw, offset) in found.items():
                views.camera[k], views.yaw_rad[k], views.offset_m[k] = cam, yaw, offset
            pending = pending[~np.isin(pending, list(found))]
        return views

    def _attempt(self, world_m, pivot, relative, coarse, pending, attempt, seed, epoch,
                 index) -> dict[int, tuple[int, float, np.ndarray]]:
        """One attempt for the windows ``pending``: {window: (camera, yaw, offset)} of those
        it places."""
        k = self.candidates
        streams = _FIRST_STREAM + attempt * (2 + 2 * k) + np.arange(2 + 2 * k)
        u = uniform(sample_words(seed, epoch, index[pending], streams))      # (P, 2 + 2K)
        cams = np.minimum((u[:, 0] * len(self.rig.cameras)).astype(np.int64),
                          len(self.rig.cameras) - 1)
        yaws = -math.pi + 2 * math.pi * u[:, 1]
        c, s = np.cos(yaws), np.sin(yaws)
        turn = np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)  # (P, 2, 2)
        draws = u[:, 2:].reshape(-1, k, 2)                                   # (P, K, 2)
        if self.method == "region":
            targets, feasible = self._region_targets(
                turn, relative[pending, :, self.root, :2], draws)
        else:
            targets, feasible = np.empty_like(draws), np.ones(len(pending), bool)
        found: dict[int, tuple[int, float, np.ndarray]] = {}
        for cam in np.unique(cams[feasible]):
            sel = np.flatnonzero(feasible & (cams == cam))
            camera = self.rig.cameras[int(cam)]
            if self.method == "view":
                targets[sel] = self._view_targets(camera, draws[sel])
            ok = self._candidates_visible(camera, coarse[pending[sel]], turn[sel],
                                          targets[sel])                     # (p, K)
            hit = np.flatnonzero(ok.any(1))
            first = np.argmax(ok[hit], 1)
            i = pending[sel[hit]]
            yaw = yaws[sel[hit]]
            turn_pivot = np.einsum("pij,pj->pi", turn[sel[hit]], pivot[i])
            offset = np.pad(targets[sel[hit], first] - turn_pivot, ((0, 0), (0, 1)))
            placed = camera.world_to_camera(_place(world_m[i], yaw, offset))
            full = camera.visible(placed, self.settings.margin_px,
                                  self.settings.near_m).all(axis=(1, 2))
            if self.method == "view":
                depth = placed[:, :, self.root, 2]
                full &= ((depth >= self.root_depth_m[0])
                         & (depth <= self.root_depth_m[1])).all(1)
            for j in np.flatnonzero(full):  # the full check, on what ``project`` computes
                found[int(i[j])] = (int(cam), float(yaw[j]), offset[j])
        return found

    def _region_targets(self, turn: np.ndarray, root_xy: np.ndarray, draws: np.ndarray
                        ) -> tuple[np.ndarray, np.ndarray]:
        """The region rule: floor points (P, K, 2) for the pivot, uniform in the box that
        keeps it in the rig's region and the turned root path (P, M, 2) within
        root_slack_m of it, from draws (P, K, 2) in [0, 1); and (P,) whether any exists."""
        turned = np.einsum("pij,pmj->pmi", turn, root_xy)
        region, slack = self.rig.region, self.settings.root_slack_m
        lo = np.maximum(region.lo_m, region.lo_m - slack - turned.min(1))   # (P, 2)
        hi = np.minimum(region.hi_m, region.hi_m + slack - turned.max(1))
        return lo[:, None] + draws * (hi - lo)[:, None], (lo <= hi).all(1)

    def _view_targets(self, camera, draws: np.ndarray) -> np.ndarray:
        """The view rule's floor points (p, K, 2): at a ground distance from the camera in
        the root depth range, within the camera's horizontal field of view, from draws
        (p, K, 2) in [0, 1) (the depth and visibility checks then decide)."""
        centre, axis = camera.centre_m[:2], camera.axis_world[:2]
        heading = math.atan2(axis[1], axis[0])
        half_fov = math.atan2(camera.width / 2, camera.fx)
        near, far = self.root_depth_m
        distance = near + (far - near) * draws[..., 0]
        angle = heading + half_fov * (2 * draws[..., 1] - 1)
        return centre + distance[..., None] * np.stack([np.cos(angle), np.sin(angle)], -1)

    def _candidates_visible(self, camera, coarse: np.ndarray, turn: np.ndarray,
                            targets: np.ndarray) -> np.ndarray:
        """(p, K) bool: the coarse frames (p, C, J, 3) (relative to the pivot), turned by
        ``turn`` (p, 2, 2) and moved to each floor point of ``targets`` (p, K, 2), are
        all visible (the cheap check before the full one)."""
        turn3 = np.zeros((len(turn), 3, 3))
        turn3[:, :2, :2], turn3[:, 2, 2] = turn, 1.0
        moved = np.einsum("pij,pcnj->pcni", turn3, coarse)[:, None] + np.pad(
            targets, ((0, 0), (0, 0), (0, 1)))[:, :, None, None]          # (p, K, C, J, 3)
        return camera.visible(camera.world_to_camera(moved), self.settings.margin_px,
                              self.settings.near_m).all(axis=(2, 3))

    # ------------------------------------------------------------------ projecting

    def project(self, world_m: np.ndarray, views: Views) -> tuple[np.ndarray, np.ndarray]:
        """(joints_3d_camera (B, M, J, 3) metres, joints_2d (B, M, J, 2) pixels with lens
        distortion), float64, of the windows ``world_m`` (B, M, J, 3) through their views;
        windows without a fresh view get NaN."""
        j3d = np.full(world_m.shape, np.nan)
        j2d = np.full((*world_m.shape[:-1], 2), np.nan)
        for cam in np.unique(views.camera[views.fresh]):
            sel = np.flatnonzero(views.camera == cam)
            camera = self.rig.cameras[int(cam)]
            j3d[sel] = camera.world_to_camera(_place(world_m[sel], views.yaw_rad[sel],
                                                     views.offset_m[sel]))
            j2d[sel] = camera.project(j3d[sel])
        return j3d, j2d


def _place(world_m: np.ndarray, yaw_rad: np.ndarray, offset_m: np.ndarray) -> np.ndarray:
    """``placement.apply_placement`` of n windows at once: world_m (n, M, J, 3) metres,
    yaw_rad (n,), offset_m (n, 3) -> (n, M, J, 3) placed joints (the same float64 values
    as one call per window; the tests compare with ``projection.project_view``)."""
    turn = np.array([yaw_matrix(float(y)) for y in yaw_rad]).reshape(-1, 3, 3)
    return np.matmul(world_m, turn.transpose(0, 2, 1)[:, None]) + offset_m[:, None, None]


def _spread(count: int, most: int) -> np.ndarray:
    """Up to `most` evenly spread indices of range(count), first and last included."""
    return np.unique(np.linspace(0, count - 1, min(count, most)).round().astype(np.int64))
