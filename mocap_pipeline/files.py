"""Files written whole or not at all, hashes, and reproducible ``.npz`` bytes.

Every writer goes through ``write_atomic``: the content is written under a temporary
sibling name (never a name a reader looks for), flushed to disk, renamed over the target
and the folder entry made durable, so a crash or kill leaves the old file or the new one,
never half of either.
"""

from __future__ import annotations

import errno
import hashlib
import io
import json
import os
import secrets
import stat
import zipfile
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, BinaryIO, TypeVar

import numpy as np

T = TypeVar("T")
_BLOCK = 1 << 20
# Zip members carry a fixed date and Unix attributes: np.savez stamps the current time,
# which would make every rewrite of the same arrays differ.
_ZIP_DATE = (1980, 1, 1, 0, 0, 0)
_UNIX = 3


def sha256_file(path: str | os.PathLike) -> str:
    """Hex sha256 of a file's bytes, read in 1 MiB blocks."""
    with open(path, "rb") as stream:
        return sha256_stream(stream)[0]


def sha256_stream(stream: BinaryIO) -> tuple[str, int]:
    """(hex sha256, byte count) of what `stream` holds from where it stands to its end,
    read in 1 MiB blocks: a size and a hash of the same bytes."""
    h, count = hashlib.sha256(), 0
    while block := stream.read(_BLOCK):
        h.update(block)
        count += len(block)
    return h.hexdigest(), count


class NotRegularFile(OSError):
    """What was opened is not a regular file (a FIFO, socket, device or folder); ``kind``
    says which (``file_kind``)."""

    def __init__(self, path: str | os.PathLike, kind: str) -> None:
        super().__init__(errno.EINVAL, f"not a regular file ({kind})", os.fspath(path))
        self.kind = kind


def file_kind(mode: int) -> str:
    """What a non-regular ``st_mode`` is, in words ("a FIFO", "a folder", ...)."""
    kinds = ((stat.S_ISDIR, "a folder"), (stat.S_ISFIFO, "a FIFO"), (stat.S_ISSOCK, "a socket"),
             (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"))
    return next((name for test, name in kinds if test(mode)), "not a file")


def open_regular(path: str | os.PathLike) -> BinaryIO:
    """`path` opened for reading (binary) when it is a regular file, else NotRegularFile.

    Opened without blocking (``O_NONBLOCK``, which changes nothing for regular files) and
    judged by what was opened (``fstat``), not by a look at the name before: a FIFO put
    in a file's place after any check is refused at once, never waited on.
    """
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOCTTY", 0) | \
        getattr(os, "O_BINARY", 0)
    descriptor = os.open(path, flags)
    try:
        mode = os.fstat(descriptor).st_mode
        if not stat.S_ISREG(mode):
            raise NotRegularFile(path, file_kind(mode))
        return os.fdopen(descriptor, "rb")
    except BaseException:
        os.close(descriptor)
        raise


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
