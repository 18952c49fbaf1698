"""Shards: clips (``records.Clip``) stored as Parquet or HDF5 files of one logical schema.

- ``schema``: the schema (``SCHEMA_VERSION``), file metadata and Clip <-> column helpers;
- ``parquet`` / ``hdf5``: ``write_*(path, clips, joint_set, joint_names, extra)`` and
  ``read_*(path) -> (clips, meta)``;
- ``io``: ``write_shard`` (atomic, format from the suffix), ``read_shard``, ``convert``;
- ``validate``: ``validate_shard(path) -> list of problem lines``.
"""

from .hdf5 import read_hdf5, write_hdf5
from .io import FORMATS, convert, read_shard, read_shard_data, shard_format, write_shard
from .parquet import read_parquet, write_parquet
from .schema import (
    CLIP_COLUMNS,
    FRAME_ARRAYS,
    META_KEY,
    SCHEMA_VERSION,
    Column,
    ShardData,
    arrow_schema,
    clip_to_row,
    clips_to_data,
    data_to_clips,
    row_to_clip,
)
from .validate import REPROJECTION_TOL_PX, validate_shard

__all__ = [
    "CLIP_COLUMNS", "FORMATS", "FRAME_ARRAYS", "META_KEY", "REPROJECTION_TOL_PX",
    "SCHEMA_VERSION", "Column", "ShardData", "arrow_schema", "clip_to_row", "clips_to_data",
    "convert", "data_to_clips", "read_hdf5", "read_parquet", "read_shard", "read_shard_data",
    "row_to_clip", "shard_format", "validate_shard", "write_hdf5",
    "write_parquet", "write_shard",
]
