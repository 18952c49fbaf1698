"""Rotation and curve helpers of the synthetic motions and meshes (NumPy, radians)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def axis_rotation(angle: np.ndarray, axis: int) -> np.ndarray:
    """Rotation matrices about one coordinate axis. angle (...,) rad -> (..., 3, 3)."""
    angle = np.asarray(angle, dtype=np.float64)
    c, s = np.cos(angle), np.sin(angle)
    out = np.zeros(angle.shape + (3, 3))
    i, j = [(1, 2), (2, 0), (0, 1)][axis]  # the plane the rotation turns
    out[..., axis, axis] = 1.0
    out[..., i, i] = c
    out[..., j, j] = c
    out[..., i, j] = -s
    out[..., j, i] = s
    return out


def euler_to_matrix(euler: np.ndarray) -> np.ndarray:
    """Intrinsic x-y-z Euler angles (..., 3) rad -> R = Rx @ Ry @ Rz (..., 3, 3).

    Rz acts first on a child offset, so e.g. a shoulder first lowers the arm (z) and then
    swings it forward (x) about the parent's axis.
    """
    rx = axis_rotation(euler[..., 0], 0)
    ry = axis_rotation(euler[..., 1], 1)
    rz = axis_rotation(euler[..., 2], 2)
    return rx @ ry @ rz



def smoothstep(u: np.ndarray) -> np.ndarray:
    """C1 ramp from 0 (u <= 0) to 1 (u >= 1)."""
    u = np.clip(u, 0.0, 1.0)
    return u * u * (3.0 - 2.0 * u)


def keyframes(t: np.ndarray, times: Sequence[float], values: Sequence[float]) -> np.ndarray:
    """Smoothstep interpolation through (times, values); held constant outside. t (T,) s."""
    times = np.asarray(times, dtype=np.float64)
    values = np.asarray(values, dtype=np.float64)
    i = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 2)
    span = np.maximum(times[i + 1] - times[i], 1e-9)
    s = smoothstep((t - times[i]) / span)
    return values[i] + (values[i + 1] - values[i]) * s


def relu(x: np.ndarray) -> np.ndarray:
    return np.maximum(x, 0.0)


def mirror(angles: np.ndarray) -> np.ndarray:
    """Left-side Euler angles (..., 3) -> the mirrored right-side ones (x kept, y, z negated)."""
    return angles * np.array([1.0, -1.0, -1.0])


def set_pair(euler: np.ndarray, left: int, right: int, left_val: np.ndarray,
              right_val: np.ndarray | None = None) -> None:
    """Write a joint pair given in the left side's convention (right_val defaults to left_val).

    euler (T, J, 3); values (T, 3) or (3,) rad.
    """
    euler[:, left] = left_val
    euler[:, right] = mirror(np.asarray(left_val if right_val is None else right_val))


def vec(x: np.ndarray | float = 0.0, y: np.ndarray | float = 0.0,
         z: np.ndarray | float = 0.0) -> np.ndarray:
    """Stack per-axis angle curves (T,) or scalars into (T, 3) (or (3,))."""
    return np.stack(np.broadcast_arrays(x, y, z), axis=-1).astype(np.float64)
