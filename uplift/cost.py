"""Model cost as the paper reports it (its complexity tables): parameters, FLOPs of one
forward pass, forward passes per second of 50 Hz video, poses per second measured.

- FLOPs: counted by ``torch.utils.flop_counter.FlopCounterMode`` on one window (batch 1,
  no gradients): 2 per multiply-add of every matrix product, linear layer and
  convolution, and the two products of every attention (``4 L^2 C`` per sequence of L
  tokens of width C; torch counts its CUDA attention kernels, ``forward_flops`` adds the
  CPU one). Norms, activations, softmax and additions are not counted.
- Two counts per key-frame stride s_in: ``flops`` as this model (and the authors' code)
  runs, every one of the M tokens through the spatial stage, whatever s_in; and
  ``flops_keyframes``, the spatial stage counted for the key-frames alone (their mean
  number per window at s_in, ``mean_keyframes``), which is how the paper's FLOPs fall
  with s_in: it gives the paper's figures to 1 % (N = 81, s_in 4 / 10 / 20: 560 / 539 /
  532 M, the paper 564 / 543 / 535; N = 351, s_in 5 / 10 / 20: 1051 / 992 / 962 M, the
  paper 1062 / 999 / 966; the rest is what it counts besides products).
- Per second of video at ``fps`` (50 Hz): ``fps / s_out`` forward passes (one per output
  centre, the frames between interpolated; twice that with flip averaging) and ``fps /
  s_in`` 2D poses to estimate.
- Measured: forward passes per second on a device at a batch size (``passes_per_second``:
  windows through the model per second of wall clock, after warm-up), and from it the
  poses per second, ``passes/s * s_out`` (the paper's PPS without the 2D estimation),
  and the multiple of real time, ``PPS / fps``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass

import torch
from torch.utils.flop_counter import FlopCounterMode, sdpa_flop_count

from mocap_pipeline.loader import WindowSpec

from .model import UpliftUpsample, num_parameters


def _cpu_attention_flops(query, key, value, *args, out_shape=None, **kwargs) -> int:
    """FLOPs of torch's CPU attention kernel (not in torch's table): its two products."""
    return sdpa_flop_count(query, key, value)


#: attention kernels torch's FLOP table lacks, with their counts
_EXTRA_FLOPS = {torch.ops.aten._scaled_dot_product_flash_attention_for_cpu:
                _cpu_attention_flops}


def counted_flops(fn, *args) -> int:
    """FLOPs of ``fn(*args)`` without gradients (see the module docstring)."""
    with torch.no_grad(), FlopCounterMode(display=False, custom_mapping=_EXTRA_FLOPS) as fc:
        fn(*args)
    return int(fc.get_total_flops())


def _inputs(model: UpliftUpsample, batch: int = 1, s_in: int = 1,
            device: str | torch.device = "cpu") -> tuple[torch.Tensor, torch.Tensor]:
    """(pose_2d (batch, M, J, 2), keyframe_mask (batch, M)): random 2D, every s_in-th token
    from the centre a key-frame."""
    m, j = model.cfg.tokens, model.cfg.num_joints
    gen = torch.Generator().manual_seed(0)
    mask = (torch.arange(m) - m // 2) % s_in == 0
    pose = torch.rand(batch, m, j, 2, generator=gen) * 2 - 1
    pose = pose * mask[None, :, None, None]
    return pose.to(device), mask.expand(batch, m).to(device)


def forward_flops(model: UpliftUpsample) -> int:
    """FLOPs of one forward pass on one window (all M tokens through the spatial stage,
    as the model runs whatever its key-frames)."""
    return counted_flops(model, *_inputs(model))


def spatial_flops(model: UpliftUpsample, frames: int = 1) -> int:
    """FLOPs of the spatial stage (``pose_tokens``) on `frames` frames of one window."""
    pose, _ = _inputs(model)
    return counted_flops(model.pose_tokens, pose[:, :frames])


def mean_keyframes(spec: WindowSpec, s_in: int) -> float:
    """Mean number of key-frames per window at stride `s_in` under the test protocol
    (centres at multiples of s_out, key-frames at multiples of s_in), over one period of
    centres; clip edges left out."""
    s_out, half = spec.out_stride, (spec.tokens - 1) // 2
    period = s_out * s_in // math.gcd(s_out, s_in)
    counts = [sum((t + k * s_out) % s_in == 0 for k in range(-half, half + 1))
              for t in range(0, period, s_out)]
    return sum(counts) / len(counts)


@torch.no_grad()
def passes_per_second(model: UpliftUpsample, s_in: int, batch: int,
                      device: str | torch.device, seconds: float = 2.0) -> float:
    """Windows through the model per second of wall clock (eval mode, no gradients), at
    `batch` windows a call, measured for about `seconds` after two warm-up calls."""
    model.eval()
    pose, mask = _inputs(model, batch, s_in, device)
    sync = torch.cuda.synchronize if torch.device(device).type == "cuda" else (lambda: None)
    for _ in range(2):
        model(pose, mask)
    sync()
    calls, start = 0, time.perf_counter()
    while True:
        model(pose, mask)
        calls += 1
        sync()
        elapsed = time.perf_counter() - start
        if elapsed >= seconds:
            return calls * batch / elapsed


@dataclass
class CostRow:
    """One row of the complexity table (see the module docstring for each figure)."""

    frames: int
    out_stride: int
    s_in: int
    parameters: int
    flops: int
    flops_keyframes: float
    mean_keyframes: float
    passes_per_video_s: float
    poses_2d_per_video_s: float
    passes_per_s: float | None = None
    device: str = ""
    batch: int = 0

    @property
    def poses_per_s(self) -> float | None:
        return None if self.passes_per_s is None else self.passes_per_s * self.out_stride

    @property
    def realtime(self) -> float | None:
        """Seconds of video per second of compute (without flip averaging)."""
        return None if self.passes_per_s is None else \
            self.passes_per_s / self.passes_per_video_s


def cost_rows(model: UpliftUpsample, spec: WindowSpec, strides: Sequence[int], *,
              fps: float = 50.0, device: str | torch.device | None = None,
              batch: int = 64, seconds: float = 2.0) -> list[CostRow]:
    """The complexity table of `model` for windows `spec`, one row per s_in of `strides`;
    with a `device`, forward passes per second measured there (`batch` windows a call,
    about `seconds` per row), else not measured.

    Parameters
    ----------
    model : UpliftUpsample (its tokens: ``spec.tokens``)
    spec : WindowSpec, frames N and s_out
    strides : key-frame strides s_in
    fps : float, Hz, the video's frame rate
    device, batch, seconds : where and how the speed is measured (None: not measured);
        the model is left on the CPU
    """
    full = forward_flops(model.cpu())
    per_frame = spatial_flops(model)
    rows = []
    for s_in in strides:
        k = mean_keyframes(spec, s_in)
        rows.append(CostRow(spec.frames, spec.out_stride, int(s_in), num_parameters(model),
                            full, full - spec.tokens * per_frame + k * per_frame, k,
                            fps / spec.out_stride, fps / s_in))
    if device is not None:
        model.to(device)
        for row in rows:
            row.passes_per_s = passes_per_second(model, row.s_in, batch, device, seconds)
            row.device, row.batch = str(device), batch
        model.cpu()
    return rows
