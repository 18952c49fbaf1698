"""The Uplift and Upsample model (Einfalt et al., WACV 2023), written from the paper.

Input: 2D poses on the output grid of a window (M = (N - 1) / s_out + 1 frames), of which
only key-frames carry information (``keyframe_mask``). Three sub-networks:

1. joint-wise spatial Transformer (shared by all poses): 2D joint -> d_joint embedding +
   joint position embedding, K_joint blocks, flattened and mapped to a d_temp pose token;
2. pose-wise temporal Transformer: pose tokens at key-frames, a learnable upsampling token
   elsewhere, + frame position embedding, K_temp blocks; the first block computes keys and
   values from pose tokens only (deferred upsampling-token attention); a linear head gives
   the upsampled sequence P' (M, J, 3);
3. strided Transformer blocks (convolutional feed-forward with stride r_k) reduce the
   sequence to one token; a linear head gives the refined centre pose P_t (J, 3).

Public configuration (FACTS.md): d_joint 32, d_temp 384, 4 + 4 + 3 blocks, 8 heads, MLP
ratio 2, kernel 3, drop path 0.1; strides [3, 10, 3] for 71 tokens (N = 351, s_out = 5) and
[4, 4, 3] with padding on the first two for 41 tokens (N = 81, s_out = 2).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
import torch.nn.functional as F
from torch import nn

#: the published stride schedules: tokens -> (strides, paddings)
KNOWN_STRIDES = {71: ((3, 10, 3), (0, 0, 0)), 41: ((4, 4, 3), (1, 1, 0))}


@dataclass
class ModelConfig:
    num_joints: int = 17
    tokens: int = 41                 # M, frames on the output grid
    d_joint: int = 32
    d_temp: int = 384
    spatial_blocks: int = 4
    temporal_blocks: int = 4
    strided_blocks: int = 3
    heads: int = 8
    mlp_ratio: float = 2.0
    kernel: int = 3
    drop_path: float = 0.1
    strides: tuple[int, ...] = field(default_factory=tuple)   # () = from KNOWN_STRIDES
    paddings: tuple[int, ...] = field(default_factory=tuple)

    def schedule(self) -> tuple[tuple[int, ...], tuple[int, ...]]:
        """(strides, paddings) of the strided blocks; the sequence must end at length 1."""
        if self.strides:
            strides = tuple(self.strides)
            pads = tuple(self.paddings) or (0,) * len(strides)
        elif self.tokens in KNOWN_STRIDES and self.strided_blocks == 3:
            strides, pads = KNOWN_STRIDES[self.tokens]
        else:
            strides, pads = _generic_schedule(self.tokens, self.strided_blocks, self.kernel)
        length = self.tokens
        for s, p in zip(strides, pads, strict=True):
            length = (length + 2 * p - self.kernel) // s + 1
        if length != 1 or len(strides) != self.strided_blocks:
            raise ValueError(f"strides {strides} / paddings {pads} take {self.tokens} tokens to "
                             f"{length}, not 1, in {self.strided_blocks} blocks")
        return strides, pads


def _generic_schedule(tokens: int, blocks: int, kernel: int):
    """Strides shrinking `tokens` to 1 in `blocks` steps (padding 1 except the last)."""
    strides, pads, length = [], [], tokens
    for left in range(blocks, 0, -1):
        if left == 1:
            pad = 0 if length >= kernel else (kernel - length + 1) // 2
            strides.append(max(1, length))
            pads.append(pad)
            break
        target = max(kernel, round(length ** ((left - 1) / left)))
        stride = max(1, -(-(length + 2 - kernel + 1) // target))
        strides.append(stride)
        pads.append(1)
        length = (length + 2 - kernel) // stride + 1
    return tuple(strides), tuple(pads)


class DropPath(nn.Module):
    """Stochastic depth: drop the residual branch of a whole sample with probability p."""

    def __init__(self, p: float) -> None:
        super().__init__()
        self.p = p

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if not self.training or self.p == 0.0:
            return x
        keep = torch.rand((x.shape[0],) + (1,) * (x.ndim - 1), device=x.device) >= self.p
        return x * keep.to(x.dtype) / (1 - self.p)


class Attention(nn.Module):
    """Multi-head self-attention; ``key_mask`` (B, L) bool restricts keys and values."""

    def __init__(self, dim: int, heads: int) -> None:
        super().__init__()
        self.heads = heads
        self.qkv = nn.Linear(dim, 3 * dim)
        self.proj = nn.Linear(dim, dim)

    def forward(self, x: torch.Tensor, key_mask: torch.Tensor | None = None) -> torch.Tensor:
        b, n, d = x.shape
        q, k, v = self.qkv(x).reshape(b, n, 3, self.heads, d // self.heads).permute(
            2, 0, 3, 1, 4)
        mask = None if key_mask is None else key_mask[:, None, None, :]  # (B, 1, 1, L)
        out = F.scaled_dot_product_attention(q, k, v, attn_mask=mask)
        return self.proj(out.transpose(1, 2).reshape(b, n, d))


class Block(nn.Module):
    """Pre-norm Transformer block: attention and MLP, each with a residual and drop path."""

    def __init__(self, dim: int, heads: int, mlp_ratio: float, drop_path: float) -> None:
        super().__init__()
        self.norm1, self.norm2 = nn.LayerNorm(dim), nn.LayerNorm(dim)
        self.attn = Attention(dim, heads)
        hidden = int(dim * mlp_ratio)
        self.mlp = nn.Sequential(nn.Linear(dim, hidden), nn.GELU(), nn.Linear(hidden, dim))
        self.drop = DropPath(drop_path)

    def forward(self, x: torch.Tensor, key_mask: torch.Tensor | None = None) -> torch.Tensor:
        x = x + self.drop(self.attn(self.norm1(x), key_mask))
        return x + self.drop(self.mlp(self.norm2(x)))


class StridedBlock(nn.Module):
    """Strided Transformer block: attention, then a convolutional feed-forward (kernel 1,
    then `kernel` with `stride`) that shortens the sequence; the residual keeps the tokens
    at the convolution centres."""

    def __init__(self, dim: int, heads: int, mlp_ratio: float, kernel: int, stride: int,
                 padding: int) -> None:
        super().__init__()
        self.norm1, self.norm2 = nn.LayerNorm(dim), nn.LayerNorm(dim)
        self.attn = Attention(dim, heads)
        hidden = int(dim * mlp_ratio)
        self.conv1 = nn.Conv1d(dim, hidden, 1)
        self.conv2 = nn.Conv1d(hidden, dim, kernel, stride=stride, padding=padding)
        self.stride, self.centre = stride, kernel // 2 - padding

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = x + self.attn(self.norm1(x))
        y = self.conv2(F.gelu(self.conv1(self.norm2(x).transpose(1, 2)))).transpose(1, 2)
        return x[:, self.centre:: self.stride][:, : y.shape[1]] + y


class UpliftUpsample(nn.Module):
    """pose_2d (B, M, J, 2), keyframe_mask (B, M) bool -> (sequence (B, M, J, 3),
    centre (B, J, 3)); 3D is root-relative, in the units of the training targets."""

    def __init__(self, cfg: ModelConfig | None = None) -> None:
        super().__init__()
        self.cfg = cfg = cfg or ModelConfig()
        j, dj, dt = cfg.num_joints, cfg.d_joint, cfg.d_temp
        self.joint_embed = nn.Linear(2, dj)
        self.joint_pos = nn.Parameter(torch.zeros(1, j, dj))
        self.spatial = nn.ModuleList(Block(dj, cfg.heads, cfg.mlp_ratio, cfg.drop_path)
                                     for _ in range(cfg.spatial_blocks))
        self.spatial_norm = nn.LayerNorm(dj)
        self.condense = nn.Linear(j * dj, dt)
        self.upsample_token = nn.Parameter(torch.zeros(1, 1, dt))
        self.frame_pos = nn.Parameter(torch.zeros(1, cfg.tokens, dt))
        self.temporal = nn.ModuleList(Block(dt, cfg.heads, cfg.mlp_ratio, cfg.drop_path)
                                      for _ in range(cfg.temporal_blocks))
        self.temporal_norm = nn.LayerNorm(dt)
        self.sequence_head = nn.Linear(dt, j * 3)
        strides, pads = cfg.schedule()
        self.strided = nn.ModuleList(StridedBlock(dt, cfg.heads, cfg.mlp_ratio, cfg.kernel, s, p)
                                     for s, p in zip(strides, pads, strict=True))
        self.strided_norm = nn.LayerNorm(dt)
        self.centre_head = nn.Linear(dt, j * 3)
        for p in (self.joint_pos, self.frame_pos, self.upsample_token):
            nn.init.trunc_normal_(p, std=0.02)

    def forward(self, pose_2d: torch.Tensor, keyframe_mask: torch.Tensor
                ) -> tuple[torch.Tensor, torch.Tensor]:
        b, m, j, _ = pose_2d.shape
        if m != self.cfg.tokens or j != self.cfg.num_joints:
            raise ValueError(f"input has {m} frames x {j} joints; the model was built for "
                             f"{self.cfg.tokens} x {self.cfg.num_joints}")
        x = self.joint_embed(pose_2d.reshape(b * m, j, 2)) + self.joint_pos
        for blk in self.spatial:
            x = blk(x)
        tokens = self.condense(self.spatial_norm(x).reshape(b, m, -1))        # (B, M, d_temp)
        mask = keyframe_mask.to(torch.bool)
        y = torch.where(mask[..., None], tokens, self.upsample_token) + self.frame_pos
        for i, blk in enumerate(self.temporal):
            y = blk(y, key_mask=mask if i == 0 else None)  # first block: pose tokens only
        y = self.temporal_norm(y)
        sequence = self.sequence_head(y).reshape(b, m, j, 3)
        z = y
        for blk in self.strided:
            z = blk(z)
        centre = self.centre_head(self.strided_norm(z)[:, 0]).reshape(b, j, 3)
        return sequence, centre


def num_parameters(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())
