"""Views drawn afresh for every window and pass, from the world joints a corpus stores
(``keep_world: true``: placed for its stored views; world corpora: the sequence as
recorded), by one of two rules (``view_rule``):

- ``authors`` (the authors' AMASS pre-training): one of the rig's cameras (Human3.6M: the
  28 subject-camera pairs) drawn uniformly, the world joints projected as they are, with
  no placement step; ``x/z`` and ``y/z`` are clamped to [-1, 1] before the lens
  distortion, nothing tests ``z > 0``, joints outside the image are kept. A flip mirrors
  the world window (left / right joints swapped, world x negated) and projects it
  through the same camera.
- ``in_view`` (the default): the window alone is placed by the pipeline's rule: turned
  by a yaw about the vertical line through the centre of its root path's x-y bounding
  box, that centre moved to a floor point, and accepted when every joint of every grid
  frame is in front of ``near_m`` and inside the image with ``margin_px`` to spare, with
  and without the lens (``Camera.visible``), and every frame's root depth lies in
  ``root_depth_m`` (default: the rig's own range, ``cameras.depth.rig_depth_range``,
  3.06-7.33 m for Human3.6M). Floor points follow the corpus's ``placement.method``:
  ``region`` (inside the rig's region, the root path within ``root_slack_m`` of it) or
  ``view`` (in the camera's field of view at a floor distance in the depth range).
  Each of ``attempts`` attempts draws a camera and a yaw, then ``candidates`` floor
  points; the first candidate in that order that fits is taken. A window that no
  candidate fits (a 10 m walk cannot stay 3-7 m from a camera) gets the candidate
  with the largest worst slack (``view_rules.worst_slack``: the least, in metres, of
  the near-plane and pinhole image-bound margins of the coarse frames' joints and the
  depth-range margins of every frame's root), so some of its joints leave the image;
  it is counted (``view_unplaced`` of a batch, ``ViewTally`` in training).

The draws are a pure function of (seed, pass, window) (``windows.sample_words``), so a
batch equals its windows one by one and a resumed run draws what the uninterrupted one
did. ``view_rules`` is the per-window NumPy reference, ``view_batch`` the batched torch
path (CPU or CUDA) the loader uses; tests compare the two.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ..cameras import Rig
from ..cameras.depth import depth_against, rig_depth_range
from ..convert import load_pipeline_rig
from ..errors import ConfigError
from .view_batch import BatchViews, Draws, RigTensors, Scratch, views_batch
from .view_rules import (
    FLOOR_RULES,
    VIEW_RULES,
    ViewRule,
    WindowView,
    authors_window,
    in_view_window,
)

__all__ = ["FLOOR_RULES", "VIEW_RULES", "BatchViews", "Draws", "FreshViews", "ViewRule",
           "ViewTally", "WindowView", "depth_summary", "drawn_depths", "window_tensors"]


class FreshViews:
    """Draws and projects the views of batches of world windows (see the module docstring).

    Parameters
    ----------
    rig : Rig, the cameras (and floor region) views are drawn from
    rule : ViewRule, the rule and its settings
    root : int, the root joint's index in J
    device : torch device the views are computed on (CPU or CUDA)
    dtype : torch.float32 or torch.float64, the dtype of the projection
    """

    def __init__(self, rig: Rig, rule: ViewRule, root: int,
                 device: torch.device | str = "cpu", dtype: torch.dtype = torch.float32
                 ) -> None:
        if dtype not in (torch.float32, torch.float64):
            raise ConfigError(f"view dtype must be float32 or float64, got {dtype}")
        self.rig, self.rule, self.root = rig, rule, root
        self.device, self.dtype = torch.device(device), dtype
        self.tensors = RigTensors.of(rig, rule.margin_px, self.device).cast(dtype)
        self.intrinsics = np.array([[c.fx, c.fy, c.cx, c.cy, c.width, c.height]
                                    for c in rig.cameras], np.float32)      # (C, 6)
        self.rig_range_m = rig_depth_range(rig)
        self._scratch = Scratch()

    @classmethod
    def of_corpus(cls, folder: str | Path, manifest: dict, root: int, *,
                  rule: str = "in_view", root_depth_m: tuple[float, float] | None = None,
                  device: torch.device | str = "cpu", dtype: torch.dtype = torch.float32
                  ) -> FreshViews:
        """The views of a corpus: its rig, its placement settings (margin_px, near_m,
        root_slack_m, max_retries as attempts, method as the floor rule) and the root
        depth range ``root_depth_m`` (None: the rig's own); a rig that cannot be loaded
        any more is a ConfigError naming the manifest key."""
        config = manifest.get("config", {})
        where = Path(folder) / "manifest.json"
        try:
            rig = load_pipeline_rig(str(config.get("rig", "")))
        except (ConfigError, OSError, ValueError, KeyError) as error:
            raise ConfigError(f"{where}: key 'config.rig' = {config.get('rig')!r}: the "
                              f"corpus's rig cannot be loaded ({error}); make that rig file "
                              "available at this path, or use the stored views") from None
        placement = config.get("placement", {})
        floor = str(placement.get("method", "region"))
        if floor not in FLOOR_RULES:
            raise ConfigError(f"{where}: key 'config.placement.method' = {floor!r}: views "
                              "can be drawn afresh for the 'region' and 'view' rules only")
        depth = root_depth_m or rig_depth_range(rig)
        settings = ViewRule(rule, floor, float(placement.get("margin_px", 10.0)),
                            float(placement.get("near_m", 0.5)),
                            float(placement.get("root_slack_m", 1.0)),
                            (float(depth[0]), float(depth[1])),
                            int(placement.get("max_retries", 32)))
        return cls(rig, settings, root, device, dtype)

    def draw(self, world_m: np.ndarray | torch.Tensor, seed: int, epoch: int,
             index: np.ndarray, mirrored: np.ndarray | None = None,
             flip_perm: np.ndarray | None = None) -> BatchViews:
        """The views of windows ``world_m`` (B, M, J, 3) m (world, z-up) of sample
        indices ``index`` (B,) in pass ``epoch``, computed on ``device`` in ``dtype``.

        Parameters
        ----------
        world_m : (B, M, J, 3) float array or tensor, m
        seed, epoch : int; index : (B,) int, the windows' sample indices
        mirrored : (B,) bool or None: authors rule only, windows mirrored in the world
            before projecting (the in_view rule's flips mirror the image: ``window_tensors``)
        flip_perm : (J,) int, the joint set's left / right permutation (with mirrored)
        """
        world = torch.as_tensor(world_m).to(self.device, self.dtype)
        flips = None
        if mirrored is not None and self.rule.rule == "authors":
            flips = torch.as_tensor(np.asarray(mirrored, bool), device=self.device)
            perm = torch.as_tensor(np.asarray(flip_perm), dtype=torch.long, device=self.device)
            world = torch.where(flips[:, None, None, None], world[:, :, perm], world)
        return self.draw_planes(world.permute(3, 0, 1, 2), seed, epoch, index, flips)

    def draw_planes(self, planes: np.ndarray | torch.Tensor, seed: int, epoch: int,
                    index: np.ndarray, mirrored: np.ndarray | torch.Tensor | None = None,
                    scratch: bool = False, roots: np.ndarray | torch.Tensor | None = None
                    ) -> BatchViews:
        """``draw`` of windows given as coordinate-major planes (3, B, M, J) m (world x, y,
        z: how the loader gathers them), where the joints of ``mirrored`` windows (authors
        rule) are already swapped left / right; ``scratch``: the views' tensors are work
        buffers reused by the next call; ``roots`` (3, B, M): the root joint's planes when
        gathered apart (None: taken from the planes)."""
        world = torch.as_tensor(planes).to(self.device, self.dtype).contiguous()
        roots = world[..., self.root].contiguous() if roots is None else \
            torch.as_tensor(roots).to(self.device, self.dtype).contiguous()
        flips = None
        if mirrored is not None and self.rule.rule == "authors":
            flips = torch.as_tensor(np.asarray(mirrored, bool) if isinstance(
                mirrored, np.ndarray) else mirrored, device=self.device)
        return views_batch(world, roots, self.tensors, Draws(seed, epoch, index), self.rule,
                           flips, self._scratch if scratch else None)

    def draw_reference(self, world_m: np.ndarray, seed: int, epoch: int, index: np.ndarray,
                       mirrored: np.ndarray | None = None,
                       flip_perm: np.ndarray | None = None) -> list[WindowView]:
        """``draw`` one window at a time with the NumPy float64 reference rules
        (``view_rules``): the slow, obvious path the tests hold ``draw`` to."""
        draws = Draws(seed, epoch, index)
        u = draws.uniform(np.arange(len(draws.index)), 0, self.rule.streams)
        views = []
        for b, window in enumerate(np.asarray(world_m, dtype=np.float64)):
            if self.rule.rule == "authors":
                flip = mirrored is not None and bool(mirrored[b])
                views.append(authors_window(window, self.rig, u[b],
                                            np.asarray(flip_perm) if flip else None))
            else:
                views.append(in_view_window(window, self.rig, u[b], self.rule, self.root))
        return views


def window_tensors(views: BatchViews, root: int, mask: np.ndarray,
                   negate: np.ndarray | None = None, *, numpy: bool | None = None
                   ) -> dict[str, torch.Tensor]:
    """A batch's model tensors from its views, float32 on the views' device: ``pose_2d``
    (B, M, J, 2) normalised 2D, zero where ``mask`` (B, M) is False (non-key-frames);
    ``pose_3d`` (B, M, J, 3) m, camera frame, relative to the root joint; ``root_3d``
    (B, M, 3) m. ``negate`` (B,) bool: rows whose image is mirrored (x of the 2D and of
    the camera frame negated; their joints must already be swapped left / right).

    The views' tensors are used up: the arithmetic is done in place on their planes
    (contiguous, cheap; the 2D's normalisation, mask and sign as one scale and one
    shift per frame), then each output is written once, interleaving: by NumPy
    (``numpy``; None: on the CPU, where its strided copy is the fastest) or by torch.
    The outputs are new tensors (never the views' work buffers)."""
    cam, uv = views.cam, views.lens                                    # (3|2, B, M, J)
    _, b, m, j = cam.shape
    dev = cam.device
    sign = torch.ones(b, dtype=cam.dtype, device=dev)
    if negate is not None and bool(np.any(negate)):
        sign = torch.as_tensor(np.where(negate, -1.0, 1.0), dtype=cam.dtype, device=dev)
    base = views.root                                                  # (3, B, M)
    cam.sub_(base[..., None])
    if negate is not None and bool(np.any(negate)):
        cam[0].mul_(sign[:, None, None])
        base[0].mul_(sign[:, None])
    keys = torch.as_tensor(mask, device=dev).to(cam.dtype)[None, :, :, None]
    flip = torch.stack([sign, torch.ones_like(sign)])[:, :, None, None]   # (2, B, 1, 1)
    uv.mul_(views.f_norm.T[:, :, None, None] * flip * keys)
    uv.add_(views.c_norm.T[:, :, None, None] * flip * keys)
    root_3d = base.permute(1, 2, 0).to(torch.float32).contiguous()
    if not (dev.type == "cpu" if numpy is None else numpy):
        return {"pose_2d": _interleaved(uv), "pose_3d": _interleaved(cam), "root_3d": root_3d}
    rel = np.empty((b, m, j, 3), np.float32)
    pose = np.empty((b, m, j, 2), np.float32)
    for c, plane in enumerate(cam.numpy()):
        rel[..., c] = plane   # a strided copy per coordinate: NumPy's is the fastest
    for c, plane in enumerate(uv.numpy()):
        pose[..., c] = plane
    return {"pose_2d": torch.from_numpy(pose), "pose_3d": torch.from_numpy(rel),
            "root_3d": root_3d}


def _interleaved(planes: torch.Tensor) -> torch.Tensor:
    """(C, B, M, J) planes -> a new contiguous float32 (B, M, J, C) tensor (one copy)."""
    c, b, m, j = planes.shape
    out = torch.empty((b, m, j, c), dtype=torch.float32, device=planes.device)
    return out.copy_(planes.permute(1, 2, 3, 0))


# ------------------------------------------------------------------ depths and counts

#: edges (m) of the root depth histogram of drawn views: 0.1 m bins from 0 to 20 m
DEPTH_EDGES_M = np.round(np.arange(0, 201) * 0.1, 1)


@dataclass
class ViewTally:
    """Running counts of drawn views over rows of training batches: rows, rows whose
    in_view search fell back (``unplaced``), and a histogram of root depths (m, one per
    row, ``DEPTH_EDGES_M``; depths beyond its ends in the first / last bin) with exact
    counts below / inside / above the rig's own range ``range_m``."""

    range_m: tuple[float, float]
    rows: int = 0
    unplaced: int = 0
    below: int = 0
    inside: int = 0
    above: int = 0
    histogram: list[int] = field(default_factory=lambda: [0] * (len(DEPTH_EDGES_M) - 1))

    def add(self, unplaced: np.ndarray, root_depth_m: np.ndarray) -> None:
        """Count rows: unplaced (n,) bool, root_depth_m (n,) m."""
        depth = np.asarray(root_depth_m, dtype=np.float64).reshape(-1)
        self.rows += len(depth)
        self.unplaced += int(np.asarray(unplaced).sum())
        lo, hi = self.range_m
        below, above = int((depth < lo).sum()), int((depth > hi).sum())
        self.below, self.above = self.below + below, self.above + above
        self.inside += len(depth) - below - above
        clipped = np.clip(depth, DEPTH_EDGES_M[0], DEPTH_EDGES_M[-1])
        counts = np.histogram(clipped, DEPTH_EDGES_M)[0]
        self.histogram = (np.asarray(self.histogram) + counts).tolist()

    def summary(self) -> dict[str, Any]:
        """Flat numbers for a log line: rows, unplaced and its share, the shares of root
        depths inside / below / above the rig's range, and the 5th, 50th and 95th
        percentiles of the depth (to the bin: bin centres)."""
        rows = max(self.rows, 1)
        out: dict[str, Any] = {
            "view_rows": self.rows, "view_unplaced": self.unplaced,
            "view_unplaced_share": round(self.unplaced / rows, 6),
            "view_root_depth_in_rig_range": round(self.inside / rows, 6),
            "view_root_depth_below_rig_range": round(self.below / rows, 6),
            "view_root_depth_above_rig_range": round(self.above / rows, 6)}
        out.update(depth_summary(np.asarray(self.histogram)))
        return out

    def to_dict(self) -> dict[str, Any]:
        return {"range_m": list(self.range_m), "rows": self.rows, "unplaced": self.unplaced,
                "below": self.below, "inside": self.inside, "above": self.above,
                "histogram": list(self.histogram)}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ViewTally:
        values = dict(data)
        values["range_m"] = tuple(values["range_m"])
        return cls(**values)


def depth_summary(histogram: np.ndarray) -> dict[str, float | None]:
    """Percentiles 5, 50, 95 (m, bin centres) of a root depth histogram over
    ``DEPTH_EDGES_M`` (None when empty)."""
    counts = np.asarray(histogram, dtype=np.int64)
    total = int(counts.sum())
    centres = (DEPTH_EDGES_M[:-1] + DEPTH_EDGES_M[1:]) / 2
    out: dict[str, float | None] = {}
    for q in (5, 50, 95):
        key = f"view_root_depth_p{q}_m"
        if not total:
            out[key] = None
            continue
        rank = np.searchsorted(np.cumsum(counts), q / 100 * total)
        out[key] = round(float(centres[min(int(rank), len(centres) - 1)]), 2)
    return out


def drawn_depths(depth_m: np.ndarray, rig: Rig) -> dict[str, Any]:
    """Root depths (N,) m of drawn views against the rig's own range: shares below,
    inside and above it (``cameras.depth.depth_against``) and percentiles 5 / 50 / 95."""
    depth = np.asarray(depth_m, dtype=np.float64).reshape(-1)
    out = depth_against(depth, rig_depth_range(rig))
    out["percentiles_m"] = {q: round(float(np.percentile(depth, q)), 3) if len(depth)
                            else None for q in (5, 50, 95)}
    return out
