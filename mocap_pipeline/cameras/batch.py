"""Batches of cameras: one camera per item, NumPy and torch projection with distortion."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from .camera import Camera
from .lens import pixels

if TYPE_CHECKING:
    import torch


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
    return pixels(points, get["f"], get["c"], get["k"], get["p"], opencv, True)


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

    if isinstance(camera, Camera):
        return camera.project_torch(points_camera_m)
    like = {"dtype": points_camera_m.dtype, "device": points_camera_m.device}
    ndim = points_camera_m.dim()
    f, c, k, p = (_expand(torch.as_tensor(camera[key], **like), ndim)
                  for key in ("f", "c", "k", "p"))
    mask = camera["opencv"]
    mask = mask.cpu().numpy() if isinstance(mask, torch.Tensor) else np.asarray(mask)
    opencv = _batch_mask(mask.astype(bool), ndim)
    if isinstance(opencv, np.ndarray):
        opencv = torch.as_tensor(opencv, device=points_camera_m.device)
    return pixels(points_camera_m, f, c, k, p, opencv, True)
