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


def grid_frames(centres: np.ndarray | int, num_frames: np.ndarray | int, spec: WindowSpec
                ) -> np.ndarray:
    """(..., M) int64 source frame of every output-grid token of the windows centred on
    `centres`: the grid frame itself inside the clip; before frame 0 the first grid frame
    inside the clip (``centre mod s_out``), after the last frame the last one
    (``centre + s_out * floor((T - 1 - centre) / s_out)``). This is the authors' edge
    padding (``padding_type="copy"``: numpy ``edge`` padding of the strided sequence), in
    training windows and in evaluation alike; clamping to frame 0 / T - 1 would put
    frames off the window's grid into it.

    Parameters
    ----------
    centres : int array (...,), centre frames, each in [0, T - 1] of its clip
    num_frames : int or int array broadcasting with `centres`, the clip lengths T (frames)
    spec : WindowSpec (tokens M, output stride s_out)
    """
    centres = np.asarray(centres, dtype=np.int64)
    s_out = spec.out_stride
    k_lo = -(centres // s_out)                                    # first token in the clip
    k_hi = (np.asarray(num_frames, dtype=np.int64) - 1 - centres) // s_out   # last one
    k = np.clip(spec.offsets() // s_out, k_lo[..., None], k_hi[..., None])
    return centres[..., None] + s_out * k


def window_indices(centre: int, num_frames: int, spec: WindowSpec) -> tuple[np.ndarray,
                                                                             np.ndarray]:
    """(grid frame indices (M,), their source frames with edge padding (M,):
    ``grid_frames``)."""
    return centre + spec.offsets(), grid_frames(centre, num_frames, spec)


def keyframe_mask(grid: np.ndarray, in_stride: int, phase: int) -> np.ndarray:
    """(M,) bool: frame index = phase (mod in_stride)."""
    return (grid - phase) % in_stride == 0


@dataclass(frozen=True)
class KeyframeDraws:
    """Key-frame strides and shifts given per window instead of drawn by ``PoseWindows``:
    ``in_stride`` (B,) int64 frames (s_in), ``shift`` (B,) int64 output-grid tokens: token
    j of a window (centre token M // 2) is a key-frame when ``j - M // 2 + shift`` is a
    multiple of ``s_in / s_out`` (the authors' ``rand_shift_stride_mask``)."""

    in_stride: np.ndarray
    shift: np.ndarray

    def phase(self, centre: np.ndarray, out_stride: int) -> np.ndarray:
        """(B,) key-frame phase in frames for ``keyframe_mask`` (frame index = phase mod
        s_in) of windows centred on `centre` (B,)."""
        return (np.asarray(centre, np.int64) - out_stride * self.shift) % self.in_stride


def lockstep_supported(spec: WindowSpec) -> bool:
    """Whether ``lockstep_draws`` reproduces the authors' draws for `spec`: their shift
    draw takes no random word when s_in = s_out (one choice), so with more than one
    stride their two generators then fall out of step (their N = 351 recipes)."""
    ratios = [s // spec.out_stride for s in spec.in_strides]
    return len(ratios) == 1 or min(ratios) > 1


def pcg64_words32(seed: int, positions: np.ndarray) -> np.ndarray:
    """(B,) uint64 holding 32-bit words: word number `positions` (B,) of the stream that
    numpy's ``default_rng(seed)`` gives its bounded integer draws (each 64-bit PCG64
    output split into its low, then its high half). Positions should lie close together
    (one training step's): the outputs between the smallest and the largest are made."""
    positions = np.asarray(positions, dtype=np.int64)
    if not len(positions):
        return np.zeros(0, np.uint64)
    first, last = int(positions.min()) // 2, int(positions.max()) // 2
    bits = np.random.PCG64(seed)
    bits.advance(first)
    raw = bits.random_raw(last - first + 1)[positions // 2 - first]
    return np.where(positions % 2 == 0, raw & np.uint64(0xFFFFFFFF), raw >> np.uint64(32))


def _bounded(words: np.ndarray, count: np.ndarray | int) -> np.ndarray:
    """numpy's draw of an integer in [0, count) from a 32-bit word (Lemire's multiply-
    shift, without its rare rejection: see ``lockstep_draws``)."""
    return ((words * np.asarray(count, dtype=np.uint64)) >> np.uint64(32)).astype(np.int64)


def lockstep_draws(seed: int, positions: np.ndarray, spec: WindowSpec) -> KeyframeDraws:
    """The authors' key-frame draws (``H36mSequenceGenerator`` with
    ``rand_shift_stride_mask``) of the windows at stream positions `positions` (B,): the
    position-th window of the run, counted over pass after pass (their generators are
    never reset in training).

    Their input-stride generator and their shift generator are two numpy generators of
    the same seed, each drawing once per window: ``integers(0, len(in_strides))`` and,
    with r = s_in / s_out, ``integers(-ceil((r - 1) / 2), ...)`` over r values. Both take
    the same 32-bit word, so the window at position k gets word k of ``default_rng(seed)``
    in both draws: a pure function of k (``pcg64_words32``), so that a batch, a resumed
    run and a worker draw the same. What it leaves out: numpy rejects a word and takes the
    next when ``(word * count) mod 2^32 < 2^32 mod count``; at h36m_81 only one of their
    generators does so for word 0 (when the next word draws s_in = 4) and for word
    3435973837 (s_in = 20), 3.1e-10 per window, so about one run in 18 of 120 epochs
    (184 M windows) meets one; from there on their generators run a word apart (the two
    draws then independent), where these stay in step. ConfigError when `spec` has
    several strides and s_in = s_out for one (``lockstep_supported``).

    Parameters
    ----------
    seed : int, the generators' seed (theirs: 0)
    positions : int array (B,), stream positions (close together, see ``pcg64_words32``)
    spec : WindowSpec (in_strides s_in, out_stride s_out)
    """
    if not lockstep_supported(spec):
        raise ConfigError(f"key-frame draws 'authors': input strides {spec.in_strides} at "
                          f"output stride {spec.out_stride} put the authors' generators "
                          "out of step (one has s_in = s_out), so their draws are not a "
                          "function of the window's position; use uniform draws")
    words = pcg64_words32(seed, positions)
    strides = np.asarray(spec.in_strides, dtype=np.int64)
    pick = _bounded(words, len(strides)) if len(strides) > 1 else np.zeros(len(words),
                                                                              np.int64)
    s_in = strides[pick]
    ratio = s_in // spec.out_stride
    max_shift = ratio // 2                      # = ceil((r - 1) / 2)
    count = 2 * max_shift + ratio % 2           # r values: [-max_shift, max_shift(-1)]
    shift = np.where(ratio > 1, _bounded(words, count) - max_shift, 0)
    return KeyframeDraws(s_in, shift.astype(np.int64))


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
