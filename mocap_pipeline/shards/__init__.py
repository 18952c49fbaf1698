"""Shards: clips (``records.Clip``) stored as Parquet or HDF5 files of one logical schema.

- ``schema``: the schema (``SCHEMA_VERSION``), file metadata and Clip <-> column helpers;
- ``parquet`` / ``hdf5``: ``write_*_data(path, data)`` and ``read_*_data(path, only)`` of
  ``schema.ShardData``, each format's layout and checks;
- ``io``: ``write_shard`` (atomic, format from the suffix), ``read_shard``, ``convert``;
- ``validate``: ``validate_shard(path) -> list of problem lines``;
- ``bounds`` / ``plausible``: the physical plausibility bounds (defaults, sources, the
  ``--bounds`` YAML file) and the checks of a shard's content against them;
- ``manifest``: ``manifest.json`` (build, JSON Schema, ``validate_corpus`` of a folder).
"""

from .io import FORMATS, convert, read_shard, read_shard_data, shard_format, write_shard
from .manifest import (
    IN_PROGRESS,
    SYNTHETIC_NOTICE,
    build_manifest,
    manifest_schema,
    schema_errors,
    synthetic_notice,
    unfinished_run,
    validate_corpus,
)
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
    "CLIP_COLUMNS", "FORMATS", "FRAME_ARRAYS", "IN_PROGRESS", "META_KEY", "REPROJECTION_TOL_PX",
    "SCHEMA_VERSION", "SYNTHETIC_NOTICE", "synthetic_notice", "Column", "ShardData", "arrow_schema",
    "build_manifest", "clip_to_row", "clips_to_data", "convert", "data_to_clips",
    "manifest_schema", "read_shard", "read_shard_data", "row_to_clip", "schema_errors",
    "shard_format", "unfinished_run", "validate_corpus", "validate_shard", "write_shard",
]
