"""Format-neutral shard I/O: atomic writes, reading by suffix, conversion.

Formats by suffix: ``.parquet`` (``parquet.py``), ``.h5`` / ``.hdf5`` (``hdf5.py``).
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from ..files import write_atomic
from ..records import Clip, WorldClip
from . import hdf5, parquet
from .files import file_info
from .schema import ShardData, clips_and_meta, clips_to_data

#: Format name -> file suffixes (the first is the one to use for new files).
FORMATS = {"parquet": (".parquet",), "hdf5": (".h5", ".hdf5")}


def shard_format(path: str | os.PathLike) -> str:
    """Format name ("parquet" or "hdf5") of a shard path, from its suffix."""
    suffix = Path(path).suffix.lower()
    for name, suffixes in FORMATS.items():
        if suffix in suffixes:
            return name
    known = ", ".join(s for suffixes in FORMATS.values() for s in suffixes)
    raise ValueError(f"{path}: unknown shard suffix {suffix!r} (expected one of {known})")


def write_shard(path: str | os.PathLike, clips: Sequence[Clip | WorldClip],
                format: str | None = None, *,
                joint_set: str, joint_names: Sequence[str],
                extra: Mapping[str, Any] | None = None) -> dict:
    """Write a shard atomically: a partial file is never visible under ``path``.

    format: "parquet" or "hdf5" (must agree with the suffix); None: from the suffix.
    The file is written as ``.<name>.tmp-<pid>-<random>`` in the same folder, flushed to
    disk and renamed over ``path``; on any error the temporary file is removed and ``path``
    is left as it was.
    Returns {"clips", "frames", "bytes", "sha256"}.
    """
    if format is not None and format not in FORMATS:
        raise ValueError(f"unknown shard format {format!r} (expected {', '.join(FORMATS)})")
    if format is not None and Path(path).suffix.lower() not in FORMATS[format]:
        # read_shard picks the reader by suffix: a mismatch would make the shard unreadable.
        raise ValueError(f"{path}: a {format} shard needs the suffix "
                         f"{' or '.join(FORMATS[format])}")
    format = format or shard_format(path)

    data = clips_to_data(clips, joint_set, joint_names, extra)
    writer = parquet.write_parquet_data if format == "parquet" else hdf5.write_hdf5_data
    write_atomic(path, lambda target: writer(target, data))
    return file_info(path, data)


def read_shard(path: str | os.PathLike) -> tuple[list[Clip | WorldClip], dict]:
    """Clips and file metadata of a shard of either format (chosen by suffix)."""
    return clips_and_meta(read_shard_data(path), path)


def read_shard_data(path: str | os.PathLike, verify: bool = False,
                    only: Sequence[str] | None = None) -> ShardData:
    """Columnar content of a shard of either format; verify: Parquet page CRCs too;
    only: just these clip columns and frame arrays."""
    if shard_format(path) == "parquet":
        return parquet.read_parquet_data(path, verify_pages=verify, only=only)
    return hdf5.read_hdf5_data(path, only=only)


def check_shard_schema(path: str | os.PathLike) -> dict:
    """Metadata of a shard of either format after checking its schema and metadata only
    (footer / dataset headers: no frame data is read). Raises BadInput."""
    if shard_format(path) == "parquet":
        return parquet.check_parquet_schema(path)
    return hdf5.check_hdf5_schema(path)


def convert(src: str | os.PathLike, dst: str | os.PathLike) -> dict:
    """Rewrite shard ``src`` as ``dst`` (formats from the suffixes), atomically.

    Lossless: the clips and the metadata's joint set, joint names and extra carry over;
    package_version becomes this package's. Returns what ``write_shard`` returns.
    """
    clips, meta = read_shard(src)
    return write_shard(dst, clips, joint_set=meta["joint_set"],
                       joint_names=meta["joint_names"], extra=meta["extra"])
