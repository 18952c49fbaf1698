"""The Uplift and Upsample model (Einfalt et al., WACV 2023), equal to the authors' code.

Written in PyTorch from the paper and checked line by line against the authors' public
TensorFlow model (github.com/goldbricklemon/uplift-upsample-3dhpe,
``common/net/uplift_upsample_transformer.py`` and ``vision_transformer.py``); with the weights
of a file of theirs (``uplift.weights.load_keras_h5``) it gives their outputs to float32
rounding (tests/test_uplift_official.py).

Input: 2D poses on the output grid of a window (M = (N - 1) / s_out + 1 frames, "tokens"),
of which only key-frames carry information (``keyframe_mask``, True = key-frame). Shapes:
B batch, M tokens, J joints, Cs = ``d_joint``, Ct = ``d_temp``.

1. Spatial (per frame, shared by all poses): Dense 2 -> Cs on every joint + joint PE (J, Cs),
   ``spatial_blocks`` pre-norm blocks with an exact (erf) GELU MLP, LayerNorm (eps 1e-6),
   flattened joint-major to J * Cs and mapped to a Ct pose token. Non-key-frames pass too;
   their tokens are then discarded.
2. Temporal: pose tokens at key-frames, a learnable upsampling token elsewhere, + frame PE
   (M, Ct), ``temporal_blocks`` pre-norm blocks with a ReLU MLP. The first ``duta_blocks``
   block(s) add -1e9 to the attention logits of keys at non-key-frames (deferred
   upsampling-token attention). A linear head on the last block's output (no norm) gives
   the upsampled sequence (B, M, J, 3).
3. Strided: each block adds its own learnable PE (L_in, Ct) at its input, then attention and
   a convolutional feed-forward (Conv k=1 -> ReLU -> zero pad -> Conv k=3 with stride s);
   the residual keeps the tokens under the kernel centres. 41 -> 11 -> 3 -> 1 (N = 81) or
   71 -> 23 -> 3 -> 1 (N = 351). A linear head on the last token gives the centre (B, J, 3).

Drop path rises as ``linspace(0, p, depth)`` within each stack (spatial, temporal, strided;
the configs use p = 0.1, 0.1, 0). Init as Keras: Glorot-uniform weights, zero biases,
positional encodings and the token truncated-normal (std 0.02, cut at 2 std).

Public configuration (FACTS.md, the authors' configs): d_joint 32, d_temp 384, 4 + 4 + 3
blocks, 8 heads, MLP ratio 2, qkv bias; 10,377,254 parameters for 41 tokens (N = 81,
s_out = 2, strides [4, 4, 3], paddings (1, 1), (0, 0), (0, 0)) and 10,404,902 for 71 tokens
(N = 351, s_out = 5, strides [3, 10, 3], no padding). Dropout is not implemented: every
published config sets DROP_RATE and ATTENTION_DROP_RATE to 0.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from mocap_pipeline.errors import ConfigError

from .ranges import Range, check_numbers

Pad = tuple[int, int]

#: the published stride schedules: tokens -> (strides, (left, right) zero paddings)
KNOWN_STRIDES: dict[int, tuple[tuple[int, ...], tuple[Pad, ...]]] = {
    71: ((3, 10, 3), ((0, 0), (0, 0), (0, 0))),
    41: ((4, 4, 3), ((1, 1), (0, 0), (0, 0))),
}


def _pad_pair(p: int | Pad | list[int]) -> Pad:
    """An int pads both sides (as the authors' StridedMLP does); a pair is (left, right)."""
    if isinstance(p, int):
        return (p, p)
    left, right = p
    return (int(left), int(right))


@dataclass
class ModelConfig:
    """Architecture of `UpliftUpsample`. ``drop_path`` is the highest stochastic-depth rate
    of the spatial, temporal and strided stack (a float: the same for all three); within a
    stack it rises linearly from 0. ``duta_blocks``: how many leading temporal blocks use
    deferred upsampling-token attention (the authors' FIRST_STRIDED_TOKEN_ATTENTION_LAYER).
    ``strides`` / ``paddings`` empty: from KNOWN_STRIDES, else a generic schedule."""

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
    drop_path: float | tuple[float, float, float] = (0.1, 0.1, 0.0)
    qkv_bias: bool = True
    duta_blocks: int = 1
    strides: tuple[int, ...] = field(default_factory=tuple)
    paddings: tuple[Pad, ...] = field(default_factory=tuple)

    def __post_init__(self) -> None:
        # JSON and old checkpoints give lists / ints; keep one form so configs compare equal
        if isinstance(self.drop_path, int | float):
            self.drop_path = (float(self.drop_path),) * 3
        self.drop_path = tuple(float(p) for p in self.drop_path)
        self.strides = tuple(int(s) for s in self.strides)
        self.paddings = tuple(_pad_pair(p) for p in self.paddings)

    def schedule(self) -> tuple[tuple[int, ...], tuple[Pad, ...]]:
        """(strides, (left, right) paddings) of the strided blocks; the sequence must end
        at length 1 (else a ConfigError naming the keys)."""
        if self.strides:
            strides = self.strides
            pads = self.paddings or ((0, 0),) * len(strides)
        elif self.tokens in KNOWN_STRIDES and self.strided_blocks == 3:
            strides, pads = KNOWN_STRIDES[self.tokens]
        else:
            strides, pads = _generic_schedule(self.tokens, self.strided_blocks, self.kernel)
        if len(pads) != len(strides):
            raise ConfigError(f"model.paddings: {len(pads)} (left, right) pairs for "
                              f"{len(strides)} model.strides: give one pair per stride")
        lengths = strided_lengths(self.tokens, strides, pads, self.kernel)
        if lengths[-1] != 1 or len(strides) != self.strided_blocks:
            raise ConfigError(f"model.strides {strides} / model.paddings {pads} take "
                              f"{self.tokens} tokens to {lengths[-1]}, not 1, in "
                              f"{self.strided_blocks} blocks (model.strided_blocks): give "
                              "strides and paddings that end at one token, or none")
        return strides, pads

    def check(self, where: str = "config") -> None:
        """ConfigError naming `where` and the ``model.*`` key when this architecture cannot
        be built: a value outside its range (``MODEL_RANGES``), widths the heads do not
        divide, a strided schedule that does not end at one token (``schedule``), a
        padding that puts a kernel centre outside its input (built on the meta device:
        nothing is allocated)."""
        check_numbers(self, MODEL_RANGES, where, "model.")
        if self.kernel % 2 == 0:  # the residual keeps the tokens under the kernel centres
            raise ConfigError(f"{where}: model.kernel = {self.kernel} is even; give an odd "
                              "kernel (the authors': 3)")
        if int(min(self.d_joint, self.d_temp) * self.mlp_ratio) < 1:
            raise ConfigError(f"{where}: model.mlp_ratio = {self.mlp_ratio:g} leaves no MLP "
                              f"unit in a block of width {min(self.d_joint, self.d_temp)}; "
                              "give at least 1 / width (the authors': 2)")
        for key in ("d_joint", "d_temp"):
            if getattr(self, key) % self.heads:
                raise ConfigError(f"{where}: model.{key} = {getattr(self, key)} is not "
                                  f"divisible by model.heads = {self.heads}: choose heads "
                                  "that divide d_joint and d_temp")
        try:
            self.schedule()
        except ConfigError as error:
            raise ConfigError(f"{where}: {error}") from None
        try:
            self.parameter_shapes()
        except (ValueError, RuntimeError) as error:  # a block the schedule leaves no input
            raise ConfigError(f"{where}: model.strides {self.strides} / model.paddings "
                              f"{self.paddings}: {str(error).splitlines()[0]}") from None

    def parameter_shapes(self) -> dict[str, tuple[int, ...]]:
        """{state-dict key: shape} of the model of this config, built on the meta device
        (nothing is allocated); remembered for the last few configs."""
        key = repr(self)
        if key not in _SHAPES:
            with torch.device("meta"):
                shapes = {k: tuple(v.shape) for k, v in UpliftUpsample(self).state_dict().items()}
            if len(_SHAPES) >= 16:
                _SHAPES.clear()
            _SHAPES[key] = shapes
        return _SHAPES[key]


#: ``ModelConfig.parameter_shapes`` by the config's repr
_SHAPES: dict[str, dict[str, tuple[int, ...]]] = {}


#: the allowed values of every numeric ModelConfig key (``uplift.ranges``): wide enough for
#: any model a GPU holds (the authors': d_joint 32, d_temp 384, 4 + 4 + 3 blocks, 8 heads)
MODEL_RANGES = {
    "num_joints": Range(1, 1000, "joints of the corpus's joint set"),
    "tokens": Range(1, 10_001, "frames on a window's output grid"),
    "d_joint": Range(1, 1024, "width of a joint's features"),
    "d_temp": Range(1, 4096, "width of a pose token"),
    "spatial_blocks": Range(0, 64, "blocks of the spatial stack"),
    "temporal_blocks": Range(0, 64, "blocks of the temporal stack"),
    "strided_blocks": Range(0, 64, "blocks of the strided stack"),
    "heads": Range(1, 256, "attention heads"),
    "mlp_ratio": Range(0, 64, "MLP width / block width", lo_open=True),
    "kernel": Range(1, 63, "frames under the strided convolution"),
    "drop_path": Range(0, 1, "stochastic depth rate per stack", hi_open=True),
    "duta_blocks": Range(0, 64, "temporal blocks with key-frame-only attention"),
    "strides": Range(1, 10_001, "strides of the strided blocks"),
    "paddings": Range(0, 10_001, "(left, right) zero padding of each strided block"),
}


def strided_lengths(tokens: int, strides: tuple[int, ...], pads: tuple[Pad, ...],
                    kernel: int = 3) -> list[int]:
    """Sequence lengths at the input of every strided block and after the last one, e.g.
    [41, 11, 3, 1]. For kernel 3 this is the authors' ceil((L + p0 + p1 - 2) / s)."""
    lengths = [tokens]
    for s, (p0, p1) in zip(strides, pads, strict=True):
        lengths.append((lengths[-1] + p0 + p1 - kernel) // s + 1)
    return lengths


def _generic_schedule(tokens: int, blocks: int, kernel: int
                      ) -> tuple[tuple[int, ...], tuple[Pad, ...]]:
    """Strides shrinking `tokens` to 1 in `blocks` steps (padding 1 except the last); for
    token counts the authors never trained (small test models)."""
    strides, pads, length = [], [], tokens
    for left in range(blocks, 0, -1):
        if length < 1:
            raise ConfigError(f"model.strided_blocks = {blocks} blocks of kernel {kernel} "
                              f"cannot take {tokens} tokens to 1: give fewer blocks, or "
                              "model.strides and model.paddings")
        if left == 1:
            pad = 0 if length >= kernel else (kernel - length + 1) // 2
            strides.append(max(1, length))
            pads.append((pad, pad))
            break
        target = max(kernel, round(length ** ((left - 1) / left)))
        stride = max(1, -(-(length + 2 - kernel + 1) // target))
        strides.append(stride)
        pads.append((1, 1))
        length = (length + 2 - kernel) // stride + 1
    return tuple(strides), tuple(pads)


def keras_init_(module: nn.Module) -> None:
    """Keras defaults for Dense / Conv1D: Glorot-uniform kernels, zero biases (torch's
    default is a scaled uniform). Conv fans include the kernel size in both."""
    if isinstance(module, nn.Linear | nn.Conv1d):
        nn.init.xavier_uniform_(module.weight)
        if module.bias is not None:
            nn.init.zeros_(module.bias)


def trunc_normal_002_(t: torch.Tensor) -> torch.Tensor:
    """Keras TruncatedNormal(stddev=0.02): cut at 2 std (torch's default cut is at +-2.0
    absolute, i.e. 100 std, effectively untruncated)."""
    return nn.init.trunc_normal_(t, std=0.02, a=-0.04, b=0.04)


def masked_key_bias(key_mask: torch.Tensor, dtype: torch.dtype) -> torch.Tensor:
    """(B, L) bool, True = usable key -> additive logit bias (B, 1, 1, L): 0 or -1e9, as the
    authors add; unlike a boolean mask it leaves all-masked rows uniform instead of NaN.
    (-1e9 is clipped to the dtype's range so half precision gives no -inf * 0.)"""
    neg = max(-1e9, torch.finfo(dtype).min)
    zero = torch.zeros((), dtype=dtype, device=key_mask.device)
    return torch.where(key_mask[:, None, None, :], zero, torch.full_like(zero, neg))


class DropPath(nn.Module):
    """Stochastic depth: drop the residual branch of a whole sample with probability p (a
    sample is dim 0: a frame in the spatial blocks, a window in the others)."""

    def __init__(self, p: float) -> None:
        super().__init__()
        self.p = float(p)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if not self.training or self.p == 0.0:
            return x
        keep = torch.rand((x.shape[0],) + (1,) * (x.ndim - 1), device=x.device) >= self.p
        return x * keep.to(x.dtype) / (1 - self.p)


class Attention(nn.Module):
    """Multi-head self-attention, (B, L, C) -> (B, L, C); heads are contiguous channel
    chunks, logits scaled by 1 / sqrt(C / heads). ``key_mask`` (B, L) bool, True = key and
    value usable for every query. q, k, v share one Linear (C -> 3C; rows q, k, v)."""

    def __init__(self, dim: int, heads: int, qkv_bias: bool = True) -> None:
        super().__init__()
        if dim % heads:
            raise ValueError(f"dimension {dim} is not divisible by {heads} heads")
        self.heads = heads
        self.qkv = nn.Linear(dim, 3 * dim, bias=qkv_bias)
        self.proj = nn.Linear(dim, dim)
        for part in self.qkv.weight.data.chunk(3):  # Glorot per (C, C) matrix, as Keras
            nn.init.xavier_uniform_(part)
        if qkv_bias:
            nn.init.zeros_(self.qkv.bias)
        keras_init_(self.proj)

    def _heads(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        b, n, c = x.shape
        qkv = self.qkv(x).reshape(b, n, 3, self.heads, c // self.heads)
        return qkv.permute(2, 0, 3, 1, 4).unbind(0)  # 3 x (B, H, L, C / H)

    def forward(self, x: torch.Tensor, key_mask: torch.Tensor | None = None) -> torch.Tensor:
        b, n, c = x.shape
        q, k, v = self._heads(x)
        bias = None if key_mask is None else masked_key_bias(key_mask, q.dtype)
        out = F.scaled_dot_product_attention(q, k, v, attn_mask=bias)
        return self.proj(out.transpose(1, 2).reshape(b, n, c))

    def weights(self, x: torch.Tensor, key_mask: torch.Tensor | None = None) -> torch.Tensor:
        """The softmax attention weights (B, H, L_query, L_key) of `forward`."""
        q, k, _ = self._heads(x)
        logits = q @ k.transpose(-2, -1) * q.shape[-1] ** -0.5
        if key_mask is not None:
            logits = logits + masked_key_bias(key_mask, q.dtype)
        return logits.softmax(-1)


class Block(nn.Module):
    """Pre-norm Transformer block (B, L, C) -> (B, L, C): attention and an MLP (C -> ratio * C
    -> C with `activation`), each with a residual and drop path; LayerNorm eps 1e-5."""

    def __init__(self, dim: int, heads: int, mlp_ratio: float, drop_path: float,
                 activation: type[nn.Module] = nn.GELU, qkv_bias: bool = True) -> None:
        super().__init__()
        self.norm1, self.norm2 = nn.LayerNorm(dim, eps=1e-5), nn.LayerNorm(dim, eps=1e-5)
        self.attn = Attention(dim, heads, qkv_bias)
        hidden = int(dim * mlp_ratio)
        self.mlp = nn.Sequential(nn.Linear(dim, hidden), activation(), nn.Linear(hidden, dim))
        self.mlp.apply(keras_init_)
        self.drop = DropPath(drop_path)

    def forward(self, x: torch.Tensor, key_mask: torch.Tensor | None = None) -> torch.Tensor:
        x = x + self.drop(self.attn(self.norm1(x), key_mask))
        return x + self.drop(self.mlp(self.norm2(x)))


class StridedBlock(nn.Module):
    """Strided Transformer block (B, L_in, C) -> (B, L_out, C). Adds its learnable positional
    encoding (L_in, C) at the input, then attention and a convolutional feed-forward
    (Conv k=1 to ratio * C, ReLU, zero padding (left, right), Conv `kernel` with `stride`,
    valid); the residual keeps the tokens under the kernel centres (with padding 0: drop the
    first and last token, then every `stride`-th)."""

    def __init__(self, dim: int, heads: int, mlp_ratio: float, kernel: int, stride: int,
                 padding: Pad, tokens_in: int, drop_path: float = 0.0,
                 qkv_bias: bool = True) -> None:
        super().__init__()
        self.pos = nn.Parameter(trunc_normal_002_(torch.empty(1, tokens_in, dim)))
        self.norm1, self.norm2 = nn.LayerNorm(dim, eps=1e-5), nn.LayerNorm(dim, eps=1e-5)
        self.attn = Attention(dim, heads, qkv_bias)
        hidden = int(dim * mlp_ratio)
        self.conv1 = nn.Conv1d(dim, hidden, 1)
        self.conv2 = nn.Conv1d(hidden, dim, kernel, stride=stride)
        keras_init_(self.conv1)
        keras_init_(self.conv2)
        self.stride, self.padding = stride, padding
        self.centre = kernel // 2 - padding[0]  # input index under the first kernel centre
        if not 0 <= self.centre < tokens_in:
            raise ValueError(f"padding {padding} puts the first kernel centre outside the input")
        self.drop = DropPath(drop_path)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.shape[1] != self.pos.shape[1]:
            raise ValueError(f"strided block built for {self.pos.shape[1]} tokens got "
                             f"{x.shape[1]}")
        x = x + self.pos
        x = x + self.drop(self.attn(self.norm1(x)))
        h = F.relu(self.conv1(self.norm2(x).transpose(1, 2)))
        y = self.conv2(F.pad(h, self.padding)).transpose(1, 2)
        stop = self.centre + self.stride * (y.shape[1] - 1) + 1
        return x[:, self.centre:stop:self.stride] + self.drop(y)


def _linspace(top: float, n: int) -> list[float]:
    return [float(v) for v in np.linspace(0.0, top, n)]  # numpy's, as the authors use


class UpliftUpsample(nn.Module):
    """pose_2d (B, M, J, 2), keyframe_mask (B, M) bool (True = key-frame) -> (sequence
    (B, M, J, 3), centre (B, J, 3)); 3D is root-relative, in the units of the training
    targets. Joints in the order the model was trained with (``h36m17`` for ours and for
    weights read by ``uplift.weights.load_keras_h5``)."""

    def __init__(self, cfg: ModelConfig | None = None) -> None:
        super().__init__()
        self.cfg = cfg = cfg or ModelConfig()
        j, dj, dt = cfg.num_joints, cfg.d_joint, cfg.d_temp
        p_spatial, p_temporal, p_strided = cfg.drop_path
        self.joint_embed = nn.Linear(2, dj)
        self.joint_pos = nn.Parameter(trunc_normal_002_(torch.empty(1, j, dj)))
        self.spatial = nn.ModuleList(
            Block(dj, cfg.heads, cfg.mlp_ratio, p, nn.GELU, cfg.qkv_bias)
            for p in _linspace(p_spatial, cfg.spatial_blocks))
        self.spatial_norm = nn.LayerNorm(dj, eps=1e-6)
        self.condense = nn.Linear(j * dj, dt)
        self.upsample_token = nn.Parameter(trunc_normal_002_(torch.empty(1, 1, dt)))
        self.frame_pos = nn.Parameter(trunc_normal_002_(torch.empty(1, cfg.tokens, dt)))
        self.temporal = nn.ModuleList(
            Block(dt, cfg.heads, cfg.mlp_ratio, p, nn.ReLU, cfg.qkv_bias)
            for p in _linspace(p_temporal, cfg.temporal_blocks))
        self.sequence_head = nn.Linear(dt, j * 3)
        strides, pads = cfg.schedule()
        lengths = strided_lengths(cfg.tokens, strides, pads, cfg.kernel)
        self.strided = nn.ModuleList(
            StridedBlock(dt, cfg.heads, cfg.mlp_ratio, cfg.kernel, s, pad, n, p, cfg.qkv_bias)
            for s, pad, n, p in zip(strides, pads, lengths[:-1],
                                    _linspace(p_strided, len(strides)), strict=True))
        self.centre_head = nn.Linear(dt, j * 3)
        for m in (self.joint_embed, self.condense, self.sequence_head, self.centre_head):
            keras_init_(m)

    def pose_tokens(self, pose_2d: torch.Tensor) -> torch.Tensor:
        """Spatial stage: (B, M, J, 2) -> pose tokens (B, M, Ct) (the authors'
        ``spatial_transformation``, up to and with ``spatial_to_temporal_fc``)."""
        b, m, j, _ = pose_2d.shape
        x = self.joint_embed(pose_2d.reshape(b * m, j, 2)) + self.joint_pos
        for blk in self.spatial:
            x = blk(x)
        return self.condense(self.spatial_norm(x).reshape(b, m, j * x.shape[-1]))

    def temporal_input(self, tokens: torch.Tensor, keyframe_mask: torch.Tensor
                       ) -> torch.Tensor:
        """(B, M, Ct) pose tokens -> input of the first temporal block: the upsampling token
        at non-key-frames, + frame PE."""
        return torch.where(keyframe_mask[..., None], tokens, self.upsample_token) \
            + self.frame_pos

    def temporal_features(self, pose_2d: torch.Tensor, keyframe_mask: torch.Tensor
                          ) -> torch.Tensor:
        """(B, M, J, 2), (B, M) -> output of the last temporal block (B, M, Ct) (the
        authors' ``temporal_transformation``)."""
        self._check_input(pose_2d, keyframe_mask)
        mask = keyframe_mask.to(torch.bool)
        y = self.temporal_input(self.pose_tokens(pose_2d), mask)
        for i, blk in enumerate(self.temporal):
            y = blk(y, key_mask=mask if i < self.cfg.duta_blocks else None)
        return y

    def forward(self, pose_2d: torch.Tensor, keyframe_mask: torch.Tensor
                ) -> tuple[torch.Tensor, torch.Tensor]:
        b, m, j, _ = pose_2d.shape
        y = self.temporal_features(pose_2d, keyframe_mask)
        sequence = self.sequence_head(y).reshape(b, m, j, 3)
        for blk in self.strided:
            y = blk(y)
        return sequence, self.centre_head(y[:, 0]).reshape(b, j, 3)

    def _check_input(self, pose_2d: torch.Tensor, keyframe_mask: torch.Tensor) -> None:
        b, m, j, c = pose_2d.shape
        if (m, j, c) != (self.cfg.tokens, self.cfg.num_joints, 2):
            raise ValueError(f"input has shape {tuple(pose_2d.shape)}; the model was built "
                             f"for (B, {self.cfg.tokens}, {self.cfg.num_joints}, 2)")
        if tuple(keyframe_mask.shape) != (b, m):
            raise ValueError(f"keyframe_mask has shape {tuple(keyframe_mask.shape)}, "
                             f"expected ({b}, {m})")


def num_parameters(model: nn.Module) -> int:
    """Number of scalars in the model's parameters (all are trainable)."""
    return sum(p.numel() for p in model.parameters())
