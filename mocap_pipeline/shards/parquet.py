"""Parquet shards: one row per clip, the schema of ``schema.arrow_schema``.

Layout: per-clip values are plain typed columns (strings dictionary-encoded, fixed-size
vectors as ``fixed_size_list<double, n>``). Per-frame arrays are nested lists, one entry per
frame: ``list<fixed_size_list<fixed_size_list<float, C>, J>>`` (C = 3 for joints_3d_camera
and joints_3d_world, 2 for joints_2d). In the Parquet file itself they are ordinary
3-level LISTs (DuckDB sees ``FLOAT[][][]``); the stored Arrow schema gives pyarrow, pandas
and polars the fixed sizes back. joints_3d_world is null for clips without it.
Compression: zstd; the float leaves use BYTE_STREAM_SPLIT (about 20 % smaller; a Parquet
2.8 encoding every current reader decodes); pages carry CRC checksums.
Row groups of ``ROW_GROUP_CLIPS`` clips let a loader read part of a shard. A world shard
(``corpus_kind: world``, schema 1.1) has the columns of ``schema.WORLD_LAYOUT``: the id
columns and a non-null joints_3d_world.
Metadata: ``schema.encode_meta`` JSON under the key ``mocap_pipeline``.

Reading it with pandas (each frame array is nested object arrays; stack them)::

    df = pd.read_parquet("shard.parquet")                  # one row per clip
    frames = df.joints_3d_camera[0]                        # T object arrays of J rows
    j3d = np.stack([np.stack(frame) for frame in frames])  # (T, J, 3) float32 metres

Same clips and same pyarrow version -> same bytes: pyarrow writes no timestamps and its
``created_by`` is fixed per version.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from ..errors import BadInput
from .files import shard_error
from .schema import (
    META_KEY,
    STRING,
    WORLD,
    Layout,
    ShardData,
    arrow_schema,
    layout_of,
    meta_problems,
)

ROW_GROUP_CLIPS = 64
ZSTD_LEVEL = 1  # level 3 is 1 % smaller and 1.6x slower to write
#: Encode the float32 frame leaves as BYTE_STREAM_SPLIT; False for readers that predate it.
BYTE_STREAM_SPLIT = True


def write_parquet_data(path: str | os.PathLike, data: ShardData) -> None:
    """Write columnar shard data (``schema.ShardData``) as Parquet."""
    table = data_to_table(data)
    layout = data.layout
    # Leaf column paths as Parquet names them (compliant nested types: list.element).
    float_leaves = [name + ".list.element" * 3 for name in layout.frames
                    if name in data.frames and BYTE_STREAM_SPLIT]
    strings = [column.name for column in layout.columns if column.dtype == STRING]
    pq.write_table(table, path, row_group_size=ROW_GROUP_CLIPS, compression="zstd",
                   compression_level=ZSTD_LEVEL, use_dictionary=strings,
                   use_byte_stream_split=float_leaves, use_compliant_nested_type=True,
                   write_page_checksum=True, store_schema=True)


def data_to_table(data: ShardData) -> pa.Table:
    """Arrow table (one row per clip) of columnar shard data, schema metadata included."""
    num_joints = data.meta["num_joints"]
    schema = arrow_schema(num_joints, WORLD in data.frames, data.meta, data.layout.kind)
    arrays = []
    for field in schema:
        if field.name in data.frames:
            mask = None
            if field.name in data.layout.optional:
                mask = pa.array(~np.asarray(data.has_world, dtype=bool))
            arrays.append(_frames_to_arrow(data.frames[field.name], data.offsets[field.name],
                                           field.type, mask))
        else:
            arrays.append(_column_to_arrow(data.columns[field.name], field.type))
    return pa.Table.from_arrays(arrays, schema=schema)


def _column_to_arrow(values: np.ndarray, arrow_type: pa.DataType) -> pa.Array:
    if pa.types.is_fixed_size_list(arrow_type):
        flat = pa.array(np.ascontiguousarray(values).reshape(-1), arrow_type.value_type)
        return pa.FixedSizeListArray.from_arrays(flat, type=arrow_type)
    return pa.array(list(values) if values.dtype == object else values, arrow_type)


def _frames_to_arrow(values: np.ndarray, offsets: np.ndarray, arrow_type: pa.DataType,
                     mask: pa.Array | None) -> pa.Array:
    """(N, J, C) float32 + (n + 1,) offsets -> list array of n clips (built, not copied)."""
    frame_type = arrow_type.value_type
    joint_type = frame_type.value_type
    flat = pa.array(np.ascontiguousarray(values, dtype=np.float32).reshape(-1))
    joints = pa.FixedSizeListArray.from_arrays(flat, type=joint_type)
    frames = pa.FixedSizeListArray.from_arrays(joints, type=frame_type)
    # int32 offsets count frames per row group batch: far below 2**31.
    return pa.ListArray.from_arrays(pa.array(offsets.astype(np.int32)), frames,
                                    type=arrow_type, mask=mask)


# --------------------------------------------------------------------------- reading


def read_parquet_data(path: str | os.PathLike, verify_pages: bool = False,
                      only: Sequence[str] | None = None) -> ShardData:
    """Columnar content of a Parquet shard, after checking its schema and metadata.

    verify_pages: check every page's CRC (the validator does; training readers need not).
    only: read just these columns (clip columns and frame arrays), e.g. for a loader; the
    full-schema check is then skipped.
    """
    table = pq.read_table(path, page_checksum_verification=verify_pages,
                          columns=None if only is None else list(only))
    meta = _read_meta(path, table.schema)
    layout = layout_of(meta)
    if only is None:
        _check_schema(path, table.schema, _expected(meta, layout, table.column_names))
    columns = {column.name: _column_to_numpy(table.column(column.name), column.dtype)
               for column in layout.columns if column.name in table.column_names}
    data = ShardData(meta, columns, {}, {})
    for name, (channels, _) in layout.frames.items():
        if name in table.column_names:
            array = table.column(name).combine_chunks()
            data.frames[name], data.offsets[name] = _frames_to_numpy(
                array, meta["num_joints"], channels)
            if name in layout.optional:
                data.has_world = ~np.asarray(array.is_null(), dtype=bool)
    return data


def _expected(meta: dict, layout: Layout, names: Sequence[str]) -> pa.Schema:
    """The Arrow schema a shard with this metadata and these column names must have."""
    return arrow_schema(meta["num_joints"], any(n in names for n in layout.optional),
                        kind=layout.kind)


def check_parquet_schema(path: str | os.PathLike) -> dict:
    """The metadata of a Parquet shard after checking its schema, from the file footer
    alone (no data page is read). Raises BadInput naming the file and the check."""
    try:
        schema = pq.read_schema(path)
    except (OSError, pa.ArrowException) as error:
        raise shard_error(path, "open", f"not a readable Parquet file ({error})") from None
    meta = _read_meta(path, schema)
    _check_schema(path, schema, _expected(meta, layout_of(meta), schema.names))
    return meta


def _read_meta(path: str | os.PathLike, schema: pa.Schema) -> dict:
    raw = (schema.metadata or {}).get(META_KEY.encode())
    if raw is None:
        raise shard_error(path, "metadata", f"no {META_KEY!r} key in the Parquet metadata "
                          "(not a mocap_pipeline shard)")
    try:
        meta = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as error:
        raise shard_error(path, "metadata", f"{META_KEY!r} is not JSON ({error})") from None
    if not isinstance(meta, dict):
        raise shard_error(path, "metadata", f"{META_KEY!r} is not a JSON object")
    problems = meta_problems(meta)
    if problems:
        raise BadInput(f"{path}: {problems[0]}")
    return meta


def _check_schema(path: str | os.PathLike, got: pa.Schema, expected: pa.Schema) -> None:
    if got.names != expected.names:
        missing = [n for n in expected.names if n not in got.names]
        unexpected = [n for n in got.names if n not in expected.names]
        raise shard_error(path, "schema", f"columns differ from schema: missing {missing}, "
                          f"unexpected {unexpected}" if missing or unexpected
                          else "columns are out of order")
    for field, want in zip(got, expected, strict=True):
        # Type equality ignores list item names (Parquet calls them "element").
        if not field.type.equals(want.type) or field.nullable != want.nullable:
            raise shard_error(path, "schema", f"column {field.name} is {field.type}"
                              f"{'' if field.nullable else ' not null'}, expected {want.type}"
                              f"{'' if want.nullable else ' not null'}")


def _column_to_numpy(column: pa.ChunkedArray, dtype: str) -> np.ndarray:
    if dtype == STRING:
        values = np.empty(len(column), dtype=object)
        values[:] = column.to_pylist()
        return values
    array = column.combine_chunks()
    if pa.types.is_fixed_size_list(array.type):
        size = array.type.list_size
        return array.flatten().to_numpy().reshape(len(array), size).astype(dtype, copy=False)
    return array.to_numpy().astype(dtype, copy=False)


def _frames_to_numpy(array: pa.ListArray, num_joints: int,
                     channels: int) -> tuple[np.ndarray, np.ndarray]:
    """List array of n clips -> ((N, J, C) float32 values, (n + 1,) int64 offsets).

    Null rows get 0 frames; ``flatten`` drops whatever values they may point at.
    """
    lengths = array.value_lengths().fill_null(0).to_numpy().astype(np.int64)
    offsets = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
    # A writable copy: read-only Arrow memory would make torch.from_numpy complain.
    flat = array.flatten().flatten().flatten().to_numpy(zero_copy_only=False, writable=True)
    return flat.reshape(-1, num_joints, channels), offsets
