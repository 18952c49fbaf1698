"""Windows: their spec, grid indices, key-frame masks and the seeded per-sample draws."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError


@dataclass(frozen=True)
class WindowSpec:
    """Window of ``frames`` (N, odd) at output stride ``out_stride`` (s_out); key-frame
    strides ``in_strides`` (s_in, multiples of s_out); ``eval_stride`` for evaluation."""

    frames: int = 81
    out_stride: int = 2
    in_strides: tuple[int, ...] = (4, 10, 20)
    eval_stride: int | None = None

    def __post_init__(self) -> None:
        if self.frames < 1 or self.frames % 2 == 0:
            raise ConfigError(f"window frames must be odd and positive, got {self.frames}")
        if (self.frames - 1) % (2 * self.out_stride):
            raise ConfigError(f"(frames - 1) = {self.frames - 1} must be a multiple of "
                              f"2 * out_stride = {2 * self.out_stride}")
        for s in self.in_strides + ((self.eval_stride,) if self.eval_stride else ()):
            if s % self.out_stride:
                raise ConfigError(f"input stride {s} is not a multiple of the output "
                                  f"stride {self.out_stride}")

    @property
    def tokens(self) -> int:
        """M, frames on the output grid."""
        return (self.frames - 1) // self.out_stride + 1

    def offsets(self) -> np.ndarray:
        """(M,) frame offsets of the output grid from the centre."""
        half = (self.tokens - 1) // 2
        return np.arange(-half, half + 1) * self.out_stride


def window_indices(centre: int, num_frames: int, spec: WindowSpec) -> tuple[np.ndarray,
                                                                             np.ndarray]:
    """(grid frame indices (M,), clamped into the clip for edge padding (M,))."""
    grid = centre + spec.offsets()
    return grid, np.clip(grid, 0, num_frames - 1)


def keyframe_mask(grid: np.ndarray, in_stride: int, phase: int) -> np.ndarray:
    """(M,) bool: frame index = phase (mod in_stride)."""
    return (grid - phase) % in_stride == 0


_M64 = (1 << 64) - 1


def _mix64(z: np.ndarray) -> np.ndarray:
    """splitmix64's finaliser on uint64 arrays (wrapping arithmetic)."""
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


def sample_words(seed: int, epoch: int, index: np.ndarray, streams: np.ndarray
                 ) -> np.ndarray:
    """(B, S) uint64 random words: one per sample index (B,) and stream number (S,), a pure
    function of (seed, epoch, index, stream), so that one sample and a batch of samples
    draw the same values."""
    index = np.asarray(index, dtype=np.int64).astype(np.uint64)
    streams = np.asarray(streams, dtype=np.int64).astype(np.uint64)
    with np.errstate(over="ignore"):
        key = _mix64(np.array([seed & _M64], dtype=np.uint64))
        key = _mix64(key ^ np.uint64(epoch & _M64))
        base = _mix64(key + index * np.uint64(0x9E3779B97F4A7C15))
        return _mix64(base[:, None] ^ streams[None])


def uniform(words: np.ndarray) -> np.ndarray:
    """Random words (any shape) uint64 -> float64 in [0, 1) (their top 53 bits)."""
    return (words >> np.uint64(11)).astype(np.float64) * 2.0**-53


def sample_draws(seed: int, epoch: int, index: np.ndarray) -> tuple[np.ndarray, np.ndarray,
                                                                      np.ndarray]:
    """Three independent uint64 random words per sample index (B,) (streams 1, 2, 3 of
    ``sample_words``: key-frame stride, phase, flip)."""
    words = sample_words(seed, epoch, index, np.array([1, 2, 3]))
    return words[:, 0], words[:, 1], words[:, 2]
