"""Read the authors' Keras weight files into `UpliftUpsample` (h5py only, no TensorFlow).

The authors' ``train.py`` saves ``val_model.save_weights("....h5")``: the legacy Keras HDF5
weight format. File attribute ``layer_names`` lists the model's layers; each has a group with
attribute ``weight_names`` (the order of ``layer.weights``) and datasets
``<layer>/<weight name>``. Sub-layer names inside a group (``mha_2/dense_12``) are Keras
auto-names that depend on what the process built before, so weights are matched by layer
name and position in ``weight_names`` (as the authors' ``common/utils/weight_io.py`` does),
and every position is checked against the expected kind (kernel, bias, gamma, ...) and shape.
Dense kernels are stored (in, out), Conv1D kernels (kernel, in, out).

Joint order: the authors' model reads and writes H36MOrder17P (0 r_ankle, 1 r_knee, 2 r_hip,
3 l_hip, 4 l_knee, 5 l_ankle, 6 pelvis (root), 7 neck, 8 torso, 9 head, 10 head_top,
11 r_wrist, 12 r_elbow, 13 r_shoulder, 14 l_shoulder, 15 l_elbow, 16 l_wrist), built from
our ``h36m17`` order (VideoPose3D's) with ``OFFICIAL_FROM_H36M17``. The model is equivariant
to a joint permutation except in the joint PE rows, the joint-major flattening into the pose
token and the two output heads; permuting those rows (default) gives a model that takes and
returns ``h36m17``; ``to_h36m17=False`` keeps their order.

The released models (links in the authors' README: ``h36m_351.h5``, ``h36m_351_pt.h5``,
``h36m_81.h5``, ``amass_351.h5``) were saved the same way and load the same way with their
config (``config/h36m_351.json``, ``h36m_351_pt.json``, ``h36m_81.json``, ``amass_351.json``)::

    model = load_keras_h5("h36m_351.h5", config_from_official("config/h36m_351.json"))
    sequence, centre = model(pose_2d, keyframe_mask)   # h36m17, True = key-frame

Inputs as their eval.py feeds them: 2D normalised ``X / w * 2 - [1, h / w]``, windows of
N = 351 frames sampled at s_out = 5 (71 tokens; 81 frames at s_out = 2 for ``h36m_81``),
key-frames every s_in frames aligned to the global frame index, non-key-frames zeroed;
outputs in the units of their training targets (VideoPose3D's ``data_3d_h36m.npz``), scored
after subtracting the root joint. Their README reports on Human3.6M (MPJPE, all frames, mm):
h36m_351 45.7 / 46.1 / 47.8 at s_in = 5 / 10 / 20, h36m_351_pt (AMASS pre-training)
42.6 / 43.1 / 45.0, h36m_81 47.4 / 47.9 / 49.9 at s_in = 4 / 10 / 20. The paper's Table 1
has 45.7 and 42.6 (s_in = s_out = 5) and 47.8 and 45.0 (s_in = 20); its N = 81 tables
(sparse inputs, single- vs multi-stride) have 47.4 (s_in = 4), 47.9 (10), 49.9 (20) for
the multi-stride model on all frames. Those numbers also need their evaluation protocol,
which is not part of this module: every frame a window centre, the flip-averaged *centre*
output (not the sequence output) at multiples of s_out, linear interpolation in between,
per-action averaging. ``amass_351.h5`` is the AMASS pre-training that ``h36m_351_pt`` was
fine-tuned from; they report no Human3.6M numbers for it alone.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import torch

from mocap_pipeline.errors import ConfigError

from .model import ModelConfig, UpliftUpsample

#: H36MOrder17P joint i is h36m17 joint OFFICIAL_FROM_H36M17[i] (their loader's indices)
OFFICIAL_FROM_H36M17 = (3, 2, 1, 4, 5, 6, 0, 8, 7, 9, 10, 16, 15, 14, 11, 12, 13)
#: h36m17 joint j is H36MOrder17P joint H36M17_FROM_OFFICIAL[j]
H36M17_FROM_OFFICIAL = tuple(int(i) for i in np.argsort(OFFICIAL_FROM_H36M17))

Convert = Callable[[np.ndarray], np.ndarray]


class WeightFileError(ConfigError, ValueError):
    """The weight file cannot be read, does not fit the model configuration, or points
    outside itself (names the file, the layer and the dataset)."""


@dataclass(frozen=True)
class _Slot:
    """One stored weight: its kind (last name part, e.g. ``kernel``), the shape Keras
    stores, the tensor of ours it fills and how to turn the array into our layout."""

    kind: str
    shape: tuple[int, ...]
    target: torch.Tensor
    convert: Convert


def _same(a: np.ndarray) -> np.ndarray:
    return a


def _dense_kernel(a: np.ndarray) -> np.ndarray:
    return a.T  # Keras (in, out) -> torch (out, in)


def _conv_kernel(a: np.ndarray) -> np.ndarray:
    return a.transpose(2, 1, 0)  # Keras (k, in, out) -> torch (out, in, k)


def _joint_rows(joint_axis: int, order: tuple[int, ...] | None, split: int) -> Convert:
    """Reorder the joint blocks (`split` values each) along `joint_axis` of a stored
    array: row j of ours is row order[j] of theirs."""
    def convert(a: np.ndarray) -> np.ndarray:
        if order is None:
            return a
        shape, axis = a.shape, joint_axis % a.ndim
        blocks = a.reshape(shape[:axis] + (len(order), split) + shape[axis + 1:])
        return np.take(blocks, order, axis=axis).reshape(shape)
    return convert


def _then(first: Convert, second: Convert) -> Convert:
    return lambda a: second(first(a))


def _dense(lin: torch.nn.Linear, rows: Convert = _same, out_rows: Convert = _same
           ) -> list[_Slot]:
    """Kernel and bias of a Dense; `rows` reorders the kernel's input rows, `out_rows` the
    output columns (and the bias)."""
    out_f, in_f = lin.weight.shape
    return [_Slot("kernel", (in_f, out_f), lin.weight.data,
                  _then(_then(rows, out_rows), _dense_kernel)),
            _Slot("bias", (out_f,), lin.bias.data, out_rows)]


def _norm(ln: torch.nn.LayerNorm) -> list[_Slot]:
    (c,) = ln.weight.shape
    return [_Slot("gamma", (c,), ln.weight.data, _same),
            _Slot("beta", (c,), ln.bias.data, _same)]


def _attention(attn) -> list[_Slot]:
    """q, k, v (three Dense of theirs) fill the row blocks of our fused qkv, then proj."""
    c = attn.proj.weight.shape[0]
    slots = []
    for i in range(3):
        slots.append(_Slot("kernel", (c, c), attn.qkv.weight.data[i * c:(i + 1) * c],
                           _dense_kernel))
        if attn.qkv.bias is not None:
            slots.append(_Slot("bias", (c,), attn.qkv.bias.data[i * c:(i + 1) * c], _same))
    return slots + _dense(attn.proj)


def _conv(conv: torch.nn.Conv1d) -> list[_Slot]:
    out_c, in_c, k = conv.weight.shape
    return [_Slot("kernel", (k, in_c, out_c), conv.weight.data, _conv_kernel),
            _Slot("bias", (out_c,), conv.bias.data, _same)]


def _pe(p: torch.nn.Parameter) -> list[_Slot]:
    return [_Slot("positional_encoding_weights", tuple(p.shape[1:]), p.data,
                  lambda a: a[None])]


def _block(blk) -> list[_Slot]:
    """weight_names order of the authors' TransformerBlock / StridedTransformerBlock."""
    mlp = _dense(blk.mlp[0]) + _dense(blk.mlp[2]) if hasattr(blk, "mlp") else \
        _conv(blk.conv1) + _conv(blk.conv2)
    return _norm(blk.norm1) + _attention(blk.attn) + _norm(blk.norm2) + mlp


def keras_layout(model: UpliftUpsample, to_h36m17: bool = True) -> dict[str, list[_Slot]]:
    """The authors' layer name -> the weights that layer stores, in ``weight_names``
    order, each bound to the tensor of `model` it fills."""
    cfg = model.cfg
    order = H36M17_FROM_OFFICIAL if to_h36m17 else None
    if order is not None and cfg.num_joints != len(order):
        raise WeightFileError(f"joint permutation to h36m17 needs 17 joints, the model has "
                              f"{cfg.num_joints}; pass to_h36m17=False")
    token = model.upsample_token
    layout = {
        "keypoint_embedding": _dense(model.joint_embed),
        "spatial_pe": [_Slot("positional_encoding_weights", tuple(model.joint_pos.shape[1:]),
                             model.joint_pos.data,
                             _then(_joint_rows(0, order, 1), lambda a: a[None]))],
        "temporal_pe": _pe(model.frame_pos),
        "strided_input_token_layer": [_Slot("learnable_masked_token", (token.shape[-1],),
                                            token.data, lambda a: a[None, None])],
        "spatial_norm": _norm(model.spatial_norm),
        "spatial_to_temporal_fc": _dense(model.condense,
                                         rows=_joint_rows(0, order, cfg.d_joint)),
        "temporal_fc": _dense(model.sequence_head, out_rows=_joint_rows(-1, order, 3)),
        "strided_temporal_fc": _dense(model.centre_head, out_rows=_joint_rows(-1, order, 3)),
    }
    for i, blk in enumerate(model.strided, 1):
        layout[f"strided_temporal_pe_{i}"] = _pe(blk.pos)
        layout[f"strided_temporal_block_{i}"] = _block(blk)
    for name, blocks in (("spatial_block", model.spatial), ("temporal_block", model.temporal)):
        for i, blk in enumerate(blocks, 1):
            layout[f"{name}_{i}"] = _block(blk)
    return layout


def _text(v: bytes | str) -> str:
    return v.decode("utf8") if isinstance(v, bytes) else str(v)


def _member(group: h5py.Group, name: str, path: str, kind: type) -> Any:
    """``group[name]`` (a ``/``-separated path) when every step is a hard link inside this
    file and the end is a `kind` (h5py.Group or h5py.Dataset); else WeightFileError.
    Soft and external links are refused: weights come from this file alone."""
    node = group
    for part in name.split("/"):
        link = node.get(part, getlink=True) if isinstance(node, h5py.Group) else None
        if link is None:
            raise WeightFileError(f"{path}: '{name}' is missing (no '{part}' in "
                                  f"'{node.name}'); the file is incomplete or another model's")
        if not isinstance(link, h5py.HardLink):
            raise WeightFileError(f"{path}: '{name}' is a {type(link).__name__} to "
                                  "elsewhere; a weight file must hold its weights itself")
        node = node[part]
    if not isinstance(node, kind):
        raise WeightFileError(f"{path}: '{name}' is not an HDF5 {kind.__name__.lower()}")
    return node


def _stored_layers(f: h5py.File, path: str) -> tuple[h5py.Group, dict[str, list[str]]]:
    """The group holding the layers (a full-model file nests them in ``model_weights``) and
    layer name -> weight_names for every layer with weights, in ``layer_names`` order (not
    f.keys(): Keras 2.15 adds an empty ``top_level_model_weights``)."""
    root = f
    if "layer_names" not in f.attrs and "model_weights" in f:
        root = _member(f, "model_weights", path, h5py.Group)
    if "layer_names" not in root.attrs:
        raise WeightFileError(f"{path}: no 'layer_names' attribute; not a legacy Keras HDF5 "
                              "weight file")
    stored = {}
    for name in _texts(root.attrs["layer_names"], path, "layer_names"):
        group = _member(root, name, path, h5py.Group)
        names = _texts(group.attrs.get("weight_names", []), path, f"{name}: weight_names")
        if names:
            stored[name] = names
    return root, stored


def _texts(values: Any, path: str, what: str) -> list[str]:
    """An attribute holding names, as strings (WeightFileError for other contents)."""
    array = np.asarray(values)
    if array.size == 0:   # a layer without weights (Keras writes an empty attribute)
        return []
    if array.ndim != 1 or array.dtype.kind not in "SUO":
        raise WeightFileError(f"{path}: attribute {what} is not a list of names")
    return [_text(v) for v in array]


def _check_layers(path: str, expected: Mapping[str, list[_Slot]],
                  stored: Mapping[str, list[str]]) -> None:
    missing = [n for n in expected if n not in stored]
    extra = [n for n in stored if n not in expected]
    if missing or extra:
        raise WeightFileError(f"{path}: layers do not match the model configuration; "
                              f"missing in the file: {missing or 'none'}; in the file but not "
                              f"in the model: {extra or 'none'}")


def _read_slot(root: h5py.Group, path: str, layer: str, name: str, slot: _Slot) -> None:
    where = f"{path}: layer '{layer}', dataset '{layer}/{name}'"
    kind = name.rsplit("/", 1)[-1].split(":")[0]
    if kind != slot.kind:
        raise WeightFileError(f"{where} is a '{kind}', the model expects a '{slot.kind}' "
                              "at this position")
    data = _member(root, f"{layer}/{name}", path, h5py.Dataset)
    if data.is_virtual or data.external:  # their bytes live in other files
        how = "a virtual dataset" if data.is_virtual else "external raw storage"
        raise WeightFileError(f"{where} is stored outside the file ({how}); a weight file "
                              "must hold its weights itself")
    if tuple(data.shape) != slot.shape:
        raise WeightFileError(f"{where} has shape {tuple(data.shape)}; the model "
                              f"configuration expects {slot.shape}")
    if data.dtype.kind != "f":
        raise WeightFileError(f"{where} holds {data.dtype}, not floating-point weights")
    raw = np.asarray(data)
    if not np.isfinite(raw).all():
        raise WeightFileError(f"{where} holds {int((~np.isfinite(raw)).sum())} NaN or "
                              "infinite values; the file is damaged or from a diverged run")
    value = np.ascontiguousarray(slot.convert(raw))
    slot.target.copy_(torch.from_numpy(value).to(slot.target.dtype))


def _open(path: str) -> h5py.File:
    """The HDF5 file at `path`, read-only (WeightFileError when it is none: missing, not
    HDF5, truncated)."""
    try:
        return h5py.File(path, "r")
    except (OSError, ValueError) as exc:
        raise WeightFileError(f"{path}: not a readable HDF5 file ({exc}); give the authors' "
                              "Keras weight file (.h5), whole") from None


def load_keras_h5(path: str | Path, config: ModelConfig | Mapping[str, Any] | str | Path,
                  to_h36m17: bool = True) -> UpliftUpsample:
    """Build `UpliftUpsample` for `config` (ours, or the authors' config JSON as a path or
    dict) and fill every parameter from the authors' legacy Keras HDF5 weight file `path`.
    With `to_h36m17` the model takes and returns the ``h36m17`` joint order, else theirs.
    Raises WeightFileError, naming the file, layer and dataset, for a file that is not HDF5
    or is cut short, a missing or extra layer or weight, a shape of another configuration,
    values that are not finite floats, and weights stored outside the file (soft or
    external links, virtual datasets, external raw storage). Returns the model in eval
    mode."""
    cfg = config if isinstance(config, ModelConfig) else config_from_official(config)
    model = UpliftUpsample(cfg)
    expected = keras_layout(model, to_h36m17)
    path = str(path)
    with _open(path) as f, torch.no_grad():
        root, stored = _stored_layers(f, path)
        _check_layers(path, expected, stored)
        for layer, slots in expected.items():
            names = stored[layer]
            if len(names) != len(slots):
                raise WeightFileError(f"{path}: layer '{layer}' stores {len(names)} weights "
                                      f"({names}); the model expects {len(slots)}")
            for name, slot in zip(names, slots, strict=True):
                _read_slot(root, path, layer, name, slot)
    filled = sum(s.target.numel() for slots in expected.values() for s in slots)
    if filled != sum(p.numel() for p in model.parameters()):  # guards keras_layout itself
        raise AssertionError(f"weight layout covers {filled} of the model's parameters")
    return model.eval()


#: defaults of the authors' UpliftUpsampleConfig for the keys the model reads
OFFICIAL_DEFAULTS: dict[str, Any] = {
    "ARCH": "UpliftUpsampleTransformer", "SPATIAL_EMBED_DIM": 32, "TEMPORAL_EMBED_DIM": 348,
    "MLP_RATIO": 2, "NUM_HEADS": 8, "SPATIAL_TRANSFORMER_BLOCKS": 4,
    "TEMPORAL_TRANSFORMER_BLOCKS": 4, "STRIDES": [3, 3, 3], "PADDINGS": None, "QKV_BIAS": True,
    "DROP_PATH_RATE": [0.1, 0.1, 0.0], "DROP_RATE": 0.0, "ATTENTION_DROP_RATE": 0.0,
    "OUTPUT_BN": False, "USE_REFINE": False, "TOKEN_MASK_RATE": 0.0, "NUM_KEYPOINTS": 17,
    "SEQUENCE_LENGTH": 27, "MASK_STRIDE": None, "FIRST_STRIDED_TOKEN_ATTENTION_LAYER": 0,
}


def _unsupported(c: Mapping[str, Any]) -> list[str]:
    """Settings of the authors' model that this one does not implement (none of their
    published configs uses them)."""
    mask_stride = c["MASK_STRIDE"]
    first = mask_stride[0] if isinstance(mask_stride, list) else mask_stride
    checks = {
        "USE_REFINE": bool(c["USE_REFINE"]),
        "OUTPUT_BN": bool(c["OUTPUT_BN"]),
        "DROP_RATE": float(c["DROP_RATE"]) > 0,
        "ATTENTION_DROP_RATE": float(c["ATTENTION_DROP_RATE"]) > 0,
        "TOKEN_MASK_RATE": float(c["TOKEN_MASK_RATE"]) > 0,
        "MASK_STRIDE (none or 1: no upsampling token)": first in (None, 1),
        "SPATIAL_TRANSFORMER_BLOCKS = 0": int(c["SPATIAL_TRANSFORMER_BLOCKS"]) == 0,
        "TEMPORAL_TRANSFORMER_BLOCKS = 0": int(c["TEMPORAL_TRANSFORMER_BLOCKS"]) == 0,
        "STRIDES = []": not c["STRIDES"],
    }
    return [k for k, bad in checks.items() if bad]


def config_from_official(config: Mapping[str, Any] | str | Path) -> ModelConfig:
    """Our ModelConfig from the authors' config (their JSON file or its dict, official key
    names, e.g. ``config/h36m_81.json``); missing keys take the defaults of their
    UpliftUpsampleConfig. PADDINGS null means 1 on both sides, as in their model;
    DROP_PATH_RATE is a number or one per stack."""
    given = json.loads(Path(config).read_text()) if isinstance(config, str | Path) else config
    c = {**OFFICIAL_DEFAULTS, **given}
    if c["ARCH"] != "UpliftUpsampleTransformer":
        raise ValueError(f"ARCH {c['ARCH']!r} is not the Uplift and Upsample transformer")
    bad = _unsupported(c)
    if bad:
        raise ValueError(f"settings of the authors' model not implemented here: {bad}")
    strides = tuple(int(s) for s in c["STRIDES"])
    pads = c["PADDINGS"] or [[1, 1]] * len(strides)
    return ModelConfig(
        num_joints=int(c["NUM_KEYPOINTS"]), tokens=int(c["SEQUENCE_LENGTH"]),
        d_joint=int(c["SPATIAL_EMBED_DIM"]), d_temp=int(c["TEMPORAL_EMBED_DIM"]),
        spatial_blocks=int(c["SPATIAL_TRANSFORMER_BLOCKS"]),
        temporal_blocks=int(c["TEMPORAL_TRANSFORMER_BLOCKS"]), strided_blocks=len(strides),
        heads=int(c["NUM_HEADS"]), mlp_ratio=float(c["MLP_RATIO"]),
        drop_path=c["DROP_PATH_RATE"], qkv_bias=bool(c["QKV_BIAS"]),
        duta_blocks=int(c["FIRST_STRIDED_TOKEN_ATTENTION_LAYER"]),
        strides=strides, paddings=tuple(pads))
