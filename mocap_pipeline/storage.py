"""Where a corpus is written: a local folder, or a URI that pyarrow's file systems know.

Local paths and ``file://`` URIs are written in place (atomic renames). Any other URI
(``s3://bucket/corpus``, ``gs://...``, ``hdfs://...``) is built in a local staging folder
first, with the same resume logic, and each finished file is then copied up under a
temporary name and moved to its final name (a plain upload where the store has no move),
manifest last, so the remote corpus never shows a half-written shard.
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from urllib.parse import unquote, urlparse

from .errors import ConfigError


def is_remote(location: str) -> bool:
    return "://" in location and not location.startswith("file://")


def local_path(location: str) -> Path:
    """The local folder for a path or ``file://`` URI."""
    if location.startswith("file://"):
        return Path(unquote(urlparse(location).path))
    return Path(location)


def staging_folder(location: str, base: str | Path = ".mocap-staging") -> Path:
    """A stable local folder for building a remote corpus (same URI, same folder, so a
    rerun on this machine resumes)."""
    digest = hashlib.sha256(location.encode()).hexdigest()[:16]
    return Path(base).resolve() / digest


def remote_filesystem(location: str):
    """(pyarrow FileSystem, path inside it) for a URI; ConfigError if pyarrow can't."""
    from pyarrow import fs

    try:
        return fs.FileSystem.from_uri(location)
    except (ValueError, OSError) as exc:  # unknown scheme, missing credentials, ...
        raise ConfigError(f"output {location!r}: pyarrow cannot open it ({exc}); use a local "
                          "folder, file://, or a URI of an installed pyarrow file system") \
            from None


def upload(local: Path, filesystem, remote_root: str, names: list[str]) -> None:
    """Copy `names` (relative to `local`) to `remote_root` on `filesystem`, each under a
    temporary name then moved into place; files are copied in the order given."""
    filesystem.create_dir(remote_root, recursive=True)
    for name in names:
        src = local / name
        dst = f"{remote_root.rstrip('/')}/{name}"
        parent = dst.rsplit("/", 1)[0]
        filesystem.create_dir(parent, recursive=True)
        tmp = f"{parent}/.{name.rsplit('/', 1)[-1]}.uploading"
        with open(src, "rb") as fh, filesystem.open_output_stream(tmp) as out:
            while chunk := fh.read(1 << 22):
                out.write(chunk)
        try:
            filesystem.move(tmp, dst)
        except (NotImplementedError, OSError):  # object stores: upload to the final key
            filesystem.delete_file(tmp)
            with open(src, "rb") as fh, filesystem.open_output_stream(dst) as out:
                while chunk := fh.read(1 << 22):
                    out.write(chunk)
