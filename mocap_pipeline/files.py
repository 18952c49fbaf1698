"""Files written whole or not at all, hashes, and reproducible ``.npz`` bytes.

Every writer goes through ``write_atomic``: the content is written under a temporary
sibling name (never a name a reader looks for), flushed to disk, renamed over the target
and the folder entry made durable, so a crash or kill leaves the old file or the new one,
never half of either.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import secrets
import zipfile
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

T = TypeVar("T")
_BLOCK = 1 << 20
# Zip members carry a fixed date and Unix attributes: np.savez stamps the current time,
# which would make every rewrite of the same arrays differ.
_ZIP_DATE = (1980, 1, 1, 0, 0, 0)
_UNIX = 3


def sha256_file(path: str | os.PathLike) -> str:
    """Hex sha256 of a file's bytes, read in 1 MiB blocks."""
    h = hashlib.sha256()
    with open(path, "rb") as stream:
        while block := stream.read(_BLOCK):
            h.update(block)
    return h.hexdigest()


def write_atomic(path: str | os.PathLike, write: Callable[[Path], T]) -> T:
    """Call ``write(temporary_path)``, then move the finished file to `path`; returns what
    `write` returns. On any error (or interrupt) the temporary file is removed and `path`
    is left as it was."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    temporary = path.with_name(f".{path.name}.tmp-{os.getpid()}-{secrets.token_hex(4)}")
    try:
        result = write(temporary)
        with open(temporary, "rb+") as stream:
            os.fsync(stream.fileno())
        os.replace(temporary, path)
    except BaseException:
        temporary.unlink(missing_ok=True)
        raise
    _fsync_folder(path.parent)
    return result


def _fsync_folder(folder: Path) -> None:
    """Make a rename durable (POSIX only: Windows cannot open folders)."""
    if os.name != "posix":
        return
    descriptor = os.open(folder, os.O_RDONLY)
    try:
        os.fsync(descriptor)
    finally:
        os.close(descriptor)


def write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write `data` atomically; an identical file already there is left untouched."""
    path = Path(path)
    if path.is_file() and path.stat().st_size == len(data) and path.read_bytes() == data:
        return
    write_atomic(path, lambda tmp: tmp.write_bytes(data))


def write_json(path: str | os.PathLike, data: Any) -> None:
    """Write `data` as indented, key-sorted JSON, atomically."""
    write_bytes(path, (json.dumps(data, indent=1, sort_keys=True) + "\n").encode())


def npz_bytes(arrays: Mapping[str, np.ndarray], compress: bool = False,
              allow_pickle: bool = False) -> bytes:
    """The bytes of an ``.npz`` of `arrays`, as np.savez (compress: np.savez_compressed)
    lays it out, identical on every run (fixed member dates; deflate level 6).
    allow_pickle: write object arrays (pickled), for layouts other tools require."""
    method = zipfile.ZIP_DEFLATED if compress else zipfile.ZIP_STORED
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        for key, value in arrays.items():
            member = io.BytesIO()
            np.lib.format.write_array(member, np.asanyarray(value), allow_pickle=allow_pickle)
            info = zipfile.ZipInfo(f"{key}.npy", date_time=_ZIP_DATE)
            info.create_system = _UNIX
            info.external_attr = 0o644 << 16  # a plain rw-r--r-- file, as numpy writes
            zf.writestr(info, member.getvalue(), compress_type=method, compresslevel=6)
    return buf.getvalue()


def write_npz(path: str | os.PathLike, arrays: Mapping[str, np.ndarray],
              compress: bool = True) -> Path:
    """Write ``npz_bytes(arrays, compress)`` to `path` atomically; returns the path."""
    write_bytes(path, npz_bytes(arrays, compress))
    return Path(path)
