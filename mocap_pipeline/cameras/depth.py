"""How deep a rig puts its subjects: the rig's own root depth range, and shares of depths
below, inside and above a range (the report and the loader's fresh views compare the
depths they produce with it)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from .rig import Rig

#: pelvis height (m) of a standing subject, at which the rig's depth range is taken
ROOT_HEIGHT_M = 0.9


def rig_depth_range(rig: Rig, root_height_m: float = ROOT_HEIGHT_M) -> tuple[float, float]:
    """(lo, hi) metres: camera depths of the rig's floor region at root height, over all
    cameras (depth is linear in the point, so the region's corners bound it).

    Parameters
    ----------
    rig : Rig, its cameras and floor region
    root_height_m : float, m, the height above the floor the depths are taken at
    """
    lo, hi = rig.region.lo_m, rig.region.hi_m
    corners = np.array([[x, y, root_height_m] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])])
    depth = np.concatenate([camera.world_to_camera(corners)[:, 2] for camera in rig])
    return float(depth.min()), float(depth.max())


def share(part: int, whole: int) -> float:
    """part / whole rounded to 6 digits (0 for an empty whole)."""
    return round(part / whole, 6) if whole else 0.0


def depth_against(depth_m: np.ndarray, bounds: Sequence[float]) -> dict[str, Any]:
    """Shares of root depths below, inside and above bounds.

    Parameters
    ----------
    depth_m : (N,) float, m, root depths (camera z)
    bounds : (lo, hi) m
    """
    counts = DepthCounts(bounds)
    counts.add(depth_m)
    return counts.shares()


class DepthCounts:
    """Root depths counted below, inside and above (lo, hi) metres, a batch at a time (the
    report streams a corpus's shards through one)."""

    def __init__(self, bounds: Sequence[float]) -> None:
        self.lo, self.hi = float(bounds[0]), float(bounds[1])
        self.count = self.below = self.above = 0

    def add(self, depth_m: np.ndarray) -> None:
        """Count a batch of root depths (N,) float, metres."""
        depth = np.asarray(depth_m, dtype=np.float64)
        self.count += len(depth)
        self.below += int((depth < self.lo).sum())
        self.above += int((depth > self.hi).sum())

    def shares(self) -> dict[str, Any]:
        """{"range_m", "below", "inside", "above"}: the shares of the depths counted."""
        count = max(self.count, 1)
        return {"range_m": [round(self.lo, 4), round(self.hi, 4)],
                "below": share(self.below, count),
                "inside": share(self.count - self.below - self.above, count),
                "above": share(self.above, count)}
