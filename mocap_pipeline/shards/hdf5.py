"""HDF5 shards: the schema of ``schema.py`` as frame-major datasets.

Layout (n clips, N frames in all, J joints)::

    /                          attributes: schema_version, joint_set, joint_names (strings),
                               num_joints, package_version, extra (JSON), content_sha256
    /clips/offsets             (n + 1,) int64: clip i is frames offsets[i]:offsets[i+1]
    /clips/<column>            one dataset per schema.CLIP_COLUMNS entry: (n,) UTF-8
                               variable-length strings or numbers, (n, size) float64 vectors
    /clips/has_world           (n,) bool, only when /frames/joints_3d_world exists
    /frames/joints_3d_camera   (N, J, 3) float32 metres
    /frames/joints_2d          (N, J, 2) float32 pixels
    /frames/joints_3d_world    (N, J, 3) float32 metres, optional; NaN for the frames of
                               clips whose has_world is false (keeps one set of offsets)

A world shard (``corpus_kind`` attribute ``world``, schema 1.1) has the same groups with
the world layout: ``/clips/offsets``, ``/clips/<column>`` for ``schema.ID_COLUMNS`` and
``/frames/joints_3d_world`` (N, J, 3) float32 metres for every clip; no ``has_world``.

Datasets with a unit (pixels, metres, Hz, radians) carry it as a ``unit`` attribute, the
same string the Parquet fields carry in their metadata. Frame datasets are chunked by
``CHUNK_FRAMES`` frames, shuffled, gzip-compressed (level ``GZIP_LEVEL``; gzip rather than
lzf so any HDF5 tool can read them) and Fletcher-32 checksummed. Files use the HDF5 1.10
format (``libver=("v110", "v110")``: checksummed metadata, readable by HDF5 >= 1.10) and
store no timestamps, so the same clips give the same bytes.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from typing import Any

import h5py
import numpy as np

from ..errors import BadInput
from .files import shard_error
from .schema import (
    KIND_KEY,
    STRING,
    WORLD,
    Column,
    Layout,
    ShardData,
    layout_of,
    meta_problems,
)

CHUNK_FRAMES = 1024
GZIP_LEVEL = 4
LIBVER = ("v110", "v110")

_STRING_DTYPE = h5py.string_dtype("utf-8")
_STRING_ATTRS = ("schema_version", "joint_set", "package_version", "content_sha256")


def write_hdf5_data(path: str | os.PathLike, data: ShardData) -> None:
    """Write columnar shard data (``schema.ShardData``) as HDF5 (layout: module docstring)."""
    layout = data.layout
    offsets = data.offsets[layout.primary]
    for name in layout.frames:
        if name in data.frames and name not in layout.optional and \
                not np.array_equal(data.offsets[name], offsets):
            raise ValueError(f"{name} and {layout.primary} differ in frames per clip")
    with h5py.File(path, "w", libver=LIBVER) as file:
        _write_meta(file, data.meta)
        clips, frames = file.create_group("clips"), file.create_group("frames")
        clips.create_dataset("offsets", data=offsets, track_times=False)
        for column in layout.columns:
            _write_column(clips, column, data.columns[column.name])
        for name, (_, unit) in layout.frames.items():
            if name in data.frames:
                _write_frames(frames, name, _aligned_frames(data, name, offsets), unit)
        if data.has_world is not None:
            clips.create_dataset("has_world", data=np.asarray(data.has_world, dtype=bool),
                                 track_times=False)


def _write_meta(file: h5py.File, meta: Mapping[str, Any]) -> None:
    for key in _STRING_ATTRS + ((KIND_KEY,) if KIND_KEY in meta else ()):
        file.attrs.create(key, str(meta[key]), dtype=_STRING_DTYPE)
    names = np.array(meta["joint_names"], dtype=object)
    file.attrs.create("joint_names", names, dtype=_STRING_DTYPE)
    file.attrs.create("num_joints", np.int64(meta["num_joints"]))
    file.attrs.create("extra", json.dumps(meta["extra"], sort_keys=True), dtype=_STRING_DTYPE)


def _write_column(group: h5py.Group, column: Column, values: np.ndarray) -> None:
    dtype = _STRING_DTYPE if column.dtype == STRING else np.dtype(column.dtype)
    dataset = group.create_dataset(column.name, data=values, dtype=dtype, track_times=False)
    if column.unit:  # the same unit the Parquet field metadata carries
        dataset.attrs.create("unit", column.unit, dtype=_STRING_DTYPE)


def _aligned_frames(data: ShardData, name: str, offsets: np.ndarray) -> np.ndarray:
    """(N, J, C) frames on the shared offsets; optional world frames of clips without them
    are NaN."""
    if name not in data.layout.optional:
        return data.frames[name]
    world_offsets = data.offsets[WORLD]
    aligned = np.full((int(offsets[-1]),) + data.frames[WORLD].shape[1:], np.nan, np.float32)
    for i in np.flatnonzero(data.has_world):
        aligned[offsets[i]:offsets[i + 1]] = data.frames[WORLD][world_offsets[i]:
                                                                world_offsets[i + 1]]
    return aligned


def _write_frames(group: h5py.Group, name: str, values: np.ndarray, unit: str) -> None:
    chunks = (min(CHUNK_FRAMES, len(values)),) + values.shape[1:]
    dataset = group.create_dataset(name, data=values.astype(np.float32, copy=False),
                                   chunks=chunks, compression="gzip",
                                   compression_opts=GZIP_LEVEL, shuffle=True, fletcher32=True,
                                   track_times=False)
    dataset.attrs.create("unit", unit, dtype=_STRING_DTYPE)


# --------------------------------------------------------------------------- reading


def read_hdf5_data(path: str | os.PathLike, only: Sequence[str] | None = None) -> ShardData:
    """Columnar content of an HDF5 shard, after checking its layout and metadata.

    The world joints come back in the canonical compact form (clips without them: 0 frames).
    only: read just these clip columns and frame arrays (the layout check still runs).
    """
    with h5py.File(path, "r") as file:
        meta = _read_meta(path, file)
        layout = layout_of(meta)
        _check_layout(path, file, meta["num_joints"], layout)
        clips, frames = file["clips"], file["frames"]
        offsets = clips["offsets"][()].astype(np.int64)
        columns = {column.name: _read_column(clips[column.name], column)
                   for column in layout.columns if only is None or column.name in only}
        data = ShardData(meta, columns, {}, {})
        for name in layout.frames:
            if name in frames and (only is None or name in only):
                data.frames[name] = frames[name][()].astype(np.float32, copy=False)
                data.offsets[name] = offsets
        if WORLD in layout.optional and WORLD in frames and (only is None or WORLD in only):
            data.has_world = clips["has_world"][()].astype(bool)
            _compact_world(data)
    return data


def check_hdf5_schema(path: str | os.PathLike) -> dict:
    """The metadata of an HDF5 shard after checking its groups, datasets, dtypes and shapes
    (no dataset values are read). Raises BadInput naming the file and the check."""
    try:
        file = h5py.File(path, "r")
    except OSError as error:
        raise shard_error(path, "open", f"not a readable HDF5 file ({error})") from None
    with file:
        meta = _read_meta(path, file)
        _check_layout(path, file, meta["num_joints"], layout_of(meta))
    return meta


def _read_meta(path: str | os.PathLike, file: h5py.File) -> dict:
    attrs = file.attrs
    missing = [key for key in (*_STRING_ATTRS, "joint_names", "num_joints", "extra")
               if key not in attrs]
    if missing:
        raise shard_error(path, "metadata", f"missing root attribute(s) {missing} (not a "
                          "mocap_pipeline shard?)")
    meta: dict[str, Any] = {key: _as_str(attrs[key]) for key in _STRING_ATTRS}
    if KIND_KEY in attrs:  # world shards only (view shards keep schema 1.0's attributes)
        meta[KIND_KEY] = _as_str(attrs[KIND_KEY])
    meta["joint_names"] = [_as_str(name) for name in np.atleast_1d(attrs["joint_names"])]
    meta["num_joints"] = int(attrs["num_joints"])
    try:
        meta["extra"] = json.loads(_as_str(attrs["extra"]))
    except json.JSONDecodeError as error:
        raise shard_error(path, "metadata", f"attribute extra is not JSON ({error})") from None
    problems = meta_problems(meta)
    if problems:
        raise BadInput(f"{path}: {problems[0]}")
    return meta


def _as_str(value: Any) -> str:
    return value.decode("utf-8") if isinstance(value, bytes) else str(value)


def _check_layout(path: str | os.PathLike, file: h5py.File, num_joints: int,
                  layout: Layout) -> None:
    """Raise a ``schema`` BadInput unless the groups and datasets match `layout`."""
    for group in ("clips", "frames"):
        if not isinstance(file.get(group), h5py.Group):
            raise shard_error(path, "schema", f"no group /{group}")
    clips, frames = file["clips"], file["frames"]
    offsets = clips.get("offsets")
    if not isinstance(offsets, h5py.Dataset) or offsets.ndim != 1 or len(offsets) < 2:
        raise shard_error(path, "schema", "/clips/offsets must be a 1-D dataset of n + 1 "
                          "integers")
    n = len(offsets) - 1
    with_world = WORLD in layout.optional and WORLD in frames
    expected = {"offsets", *(c.name for c in layout.columns), *(["has_world"] * with_world)}
    expected_frames = {name for name in layout.frames
                       if name not in layout.optional or with_world}
    for group, names in ((clips, expected), (frames, expected_frames)):
        missing, unexpected = sorted(names - set(group)), sorted(set(group) - names)
        if missing or unexpected:
            raise shard_error(path, "schema", f"{group.name}: missing {missing}, "
                              f"unexpected {unexpected}")
    for column in layout.columns:
        _check_column(path, clips[column.name], column, n)
    if with_world and clips["has_world"].shape != (n,):
        raise shard_error(path, "schema", f"/clips/has_world has shape "
                          f"{clips['has_world'].shape}, expected ({n},)")
    for name in expected_frames:
        _check_frames(path, frames[name], num_joints, layout.frames[name][0])


def _check_column(path: str | os.PathLike, dataset: h5py.Dataset, column: Column,
                  n: int) -> None:
    shape = (n, column.size) if column.size else (n,)
    if column.dtype == STRING:
        info = h5py.check_string_dtype(dataset.dtype)
        type_ok = info is not None and info.length is None
    else:
        want = np.dtype(column.dtype)
        type_ok = dataset.dtype.kind == want.kind and dataset.dtype.itemsize == want.itemsize
    if not type_ok or dataset.shape != shape:
        kind = "variable-length string" if column.dtype == STRING else column.dtype
        raise shard_error(path, "schema", f"{dataset.name} is {dataset.dtype} {dataset.shape}, "
                          f"expected {kind} {shape}")


def _check_frames(path: str | os.PathLike, dataset: h5py.Dataset, num_joints: int,
                  channels: int) -> None:
    if (dataset.ndim != 3 or dataset.shape[1:] != (num_joints, channels)
            or dataset.dtype.kind != "f" or dataset.dtype.itemsize != 4):
        raise shard_error(path, "schema", f"{dataset.name} is {dataset.dtype} {dataset.shape}, "
                          f"expected float32 (N, {num_joints}, {channels})")


def _read_column(dataset: h5py.Dataset, column: Column) -> np.ndarray:
    if column.dtype == STRING:
        return np.asarray(dataset.asstr()[()], dtype=object)
    return dataset[()].astype(column.dtype, copy=False)


def _compact_world(data: ShardData) -> None:
    """Aligned world frames (NaN for clips without) -> only the clips that have them."""
    offsets = data.offsets[WORLD]
    keep = np.zeros(len(data.frames[WORLD]), dtype=bool)
    lengths = np.diff(offsets)
    for i in np.flatnonzero(data.has_world):
        keep[offsets[i]:offsets[i + 1]] = True
    data.frames[WORLD] = data.frames[WORLD][keep]
    lengths = np.where(data.has_world, lengths, 0)
    data.offsets[WORLD] = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
