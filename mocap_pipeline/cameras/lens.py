"""Lens model: distortion of normalised coordinates and projection to pixels.

On x = X/Z, y = Y/Z (camera frame, z forward), r2 = x^2 + y^2,
radial = 1 + k1 r2 + k2 r2^2 + k3 r2^3:
- ``"h36m"`` (default), the Human3.6M release's model, exactly as written in its
  calibration: tan = p1 x + p2 y; x' = x (radial + tan) + p1 r2; y' = y (radial + tan) + p2 r2.
- ``"opencv"`` (Brown-Conrady, as OpenCV and Bouguet's toolbox): x' = x radial + 2 p1 x y +
  p2 (r2 + 2 x^2); y' = y radial + p1 (r2 + 2 y^2) + 2 p2 x y. Used for MPI-INF-3DHP.
Then u = fx x' + cx, v = fy y' + cy. One formula serves NumPy and torch (``distort``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

DISTORTION_MODELS = ("h36m", "opencv")


def _where(mask: Any, a: Any, b: Any) -> Any:
    """``mask ? a : b`` for a Python bool, a NumPy array or a torch tensor."""
    if isinstance(mask, (bool, np.bool_)):
        return a if mask else b
    if isinstance(mask, np.ndarray):
        return np.where(mask, a, b)
    import torch

    return torch.where(mask, a, b)


def distort(x: Any, y: Any, k: Any, p: Any, opencv: Any) -> tuple[Any, Any]:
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


def pixels(points: Any, f: Any, c: Any, k: Any, p: Any, opencv: Any, with_lens: bool) -> Any:
    """Pixels (..., 2) of camera-frame points (..., 3); parameters broadcast as in ``distort``."""
    z = points[..., 2]
    x, y = points[..., 0] / z, points[..., 1] / z
    if with_lens:
        x, y = distort(x, y, k, p, opencv)
    u = f[..., 0] * x + c[..., 0]
    v = f[..., 1] * y + c[..., 1]
    if isinstance(u, np.ndarray) or np.isscalar(u):
        return np.stack([u, v], axis=-1)
    import torch

    return torch.stack([u, v], dim=-1)
