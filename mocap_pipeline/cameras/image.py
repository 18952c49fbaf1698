"""What a model sees of an image: normalised 2D coordinates and mirror images.

One formula each, for NumPy arrays and torch tensors alike (only arithmetic and indexing),
computed in the dtype of the points, so the loader's float32 batches, its per-sample path
and the training package all give the same bits.

- Normalised 2D: ``X / w * 2 - [1, h / w]``: x runs from -1 (left edge) to 1 (right edge),
  y is scaled by the same factor (the aspect ratio is kept) and is 0 at the image centre.
- Mirror image about the camera's vertical axis: x -> -x (camera-frame metres, or
  normalised 2D, whose x is 0 at the image centre) and left / right joints swapped.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np


def _like(value: Any, points: Any) -> Any:
    """`value` (a number or an array) as an array or tensor of `points`' kind and dtype."""
    if isinstance(points, np.ndarray):
        return np.asarray(value, dtype=points.dtype)
    import torch

    return torch.as_tensor(value, dtype=points.dtype, device=points.device)


def _offset(width: Any, height: Any) -> Any:
    """``[1, h / w]`` (..., 2) of width and height arrays or tensors (...) of one dtype."""
    ratio = height / width
    if isinstance(width, np.ndarray):
        return np.stack([np.ones_like(ratio), ratio], -1)
    import torch

    return torch.stack([torch.ones_like(ratio), ratio], -1)


def normalize_pixels(pixels_px: Any, width_px: Any, height_px: Any) -> Any:
    """Pixels -> normalised 2D, ``X / w * 2 - [1, h / w]``, in the dtype of `pixels_px`.

    Parameters
    ----------
    pixels_px : float ndarray or tensor, (..., 2), pixels (u right, v down)
    width_px, height_px : number or float ndarray / tensor broadcastable to
        ``pixels_px.shape[:-1]`` (e.g. (F, 1) for (F, J, 2) frames of F cameras), pixels:
        the image size; converted to the dtype of `pixels_px` first

    Returns
    -------
    ndarray or tensor (..., 2) like `pixels_px`: x in [-1, 1] inside the image.
    """
    w, h = _like(width_px, pixels_px), _like(height_px, pixels_px)
    return pixels_px / w[..., None] * 2 - _offset(w, h)


def denormalize_pixels(normalized: Any, width_px: Any, height_px: Any) -> Any:
    """Inverse of ``normalize_pixels``: ``(X_n + [1, h / w]) * w / 2`` -> pixels (..., 2).

    Parameters
    ----------
    normalized : float ndarray or tensor, (..., 2), normalised 2D
    width_px, height_px : as for ``normalize_pixels``, pixels
    """
    w, h = _like(width_px, normalized), _like(height_px, normalized)
    return (normalized + _offset(w, h)) * w[..., None] / 2


def mirror_points(points: Any, flip_perm: Sequence[int] | np.ndarray | Any | None = None
                  ) -> Any:
    """The mirror image of joints: x negated, left and right joints swapped (a new array).

    Parameters
    ----------
    points : ndarray or tensor, (..., J, D): normalised 2D (D = 2) or camera-frame metres
        (D = 3); with ``flip_perm=None`` any (..., D), e.g. root positions (..., 3)
    flip_perm : (J,) int, the joint set's left / right permutation
        (``JointSet.flip_permutation``; a LongTensor for tensors), or None: no joint axis,
        only x negated

    Returns
    -------
    ndarray or tensor like `points` (its dtype; negation is exact).
    """
    if flip_perm is not None:
        points = points[..., flip_perm, :]
    sign = _like([-1.0] + [1.0] * (points.shape[-1] - 1), points)
    return points * sign
