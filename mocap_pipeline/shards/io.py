"""Format-neutral shard I/O: atomic writes, reading by suffix, conversion.

Formats by suffix: ``.parquet`` (``parquet.py``), ``.h5`` / ``.hdf5`` (``hdf5.py``).
"""

from __future__ import annotations

import os
import secrets
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from ..records import Clip
from . import hdf5, parquet
from .schema import ShardData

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


def write_shard(path: str | os.PathLike, clips: Sequence[Clip], format: str | None = None, *,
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

    def write(target: Path) -> dict:
        # Looked up at call time so tests (and callers) can wrap the writers.
        writer = parquet.write_parquet if format == "parquet" else hdf5.write_hdf5
        return writer(target, clips, joint_set, joint_names, extra)

    return _atomic(Path(path), write)


def _atomic(path: Path, write: Callable[[Path], dict]) -> dict:
    temporary = path.with_name(f".{path.name}.tmp-{os.getpid()}-{secrets.token_hex(4)}")
    try:
        info = write(temporary)
        _fsync(temporary)
        os.replace(temporary, path)
    except BaseException:
        temporary.unlink(missing_ok=True)
        raise
    _fsync_folder(path.parent)
    return info


def _fsync(path: Path) -> None:
    with open(path, "rb+") as stream:
        os.fsync(stream.fileno())


def _fsync_folder(folder: Path) -> None:
    """Make the rename durable (POSIX only: Windows cannot open folders)."""
    if os.name != "posix":
        return
    descriptor = os.open(folder, os.O_RDONLY)
    try:
        os.fsync(descriptor)
    finally:
        os.close(descriptor)


def read_shard(path: str | os.PathLike) -> tuple[list[Clip], dict]:
    """Clips and file metadata of a shard of either format (chosen by suffix)."""
    if shard_format(path) == "parquet":
        return parquet.read_parquet(path)
    return hdf5.read_hdf5(path)


def read_shard_data(path: str | os.PathLike, verify: bool = False,
                    only: Sequence[str] | None = None) -> ShardData:
    """Columnar content of a shard of either format; verify: Parquet page CRCs too;
    only: just these clip columns and frame arrays."""
    if shard_format(path) == "parquet":
        return parquet.read_parquet_data(path, verify_pages=verify, only=only)
    return hdf5.read_hdf5_data(path, only=only)


def convert(src: str | os.PathLike, dst: str | os.PathLike) -> dict:
    """Rewrite shard ``src`` as ``dst`` (formats from the suffixes), atomically.

    Lossless: the clips and the metadata's joint set, joint names and extra carry over;
    package_version becomes this package's. Returns what ``write_shard`` returns.
    """
    clips, meta = read_shard(src)
    return write_shard(dst, clips, joint_set=meta["joint_set"],
                       joint_names=meta["joint_names"], extra=meta["extra"])
