"""Where a corpus is written: a local folder, or a URI that pyarrow's file systems know.

Local paths and ``file://`` URIs are written in place (atomic renames). Any other URI
(``s3://bucket/corpus``, ``gs://...``, ``hdfs://...``) is built in a local staging folder
first, with the same resume logic, and each finished file is then copied up under a
temporary name and moved to its final name (a plain upload where the store has no move),
manifest last, so the remote corpus never shows a half-written shard.

The output folder itself: one run at a time holds its lock (``exclusive``); what a killed
run left (temporary files, shards of an older plan) is cleaned before a run.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
from collections.abc import Iterator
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


# ---------------------------------------------------------------------- the output folder

#: the output folder's lock file (it holds the pid of the run writing there)
LOCK_FILE = ".mocap-pipeline.lock"


@contextlib.contextmanager
def exclusive(out: Path) -> Iterator[None]:
    """Hold an exclusive lock on the output folder for a whole run: a second run on the
    same folder would delete the first's temporary files and mix two corpora."""
    import fcntl

    with open(out / LOCK_FILE, "a+") as lock:
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            lock.seek(0)
            holder = lock.read().strip() or "?"
            raise ConfigError(f"{out}: another run (pid {holder}) is writing here; wait for "
                              "it to finish or choose another --output") from None
        lock.seek(0)
        lock.truncate()
        lock.write(f"{os.getpid()}\n")
        lock.flush()
        try:
            yield
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)


def clean_temporaries(out: Path) -> None:
    """Remove temporary files a killed run left (never visible under a final name)."""
    for folder in (out, out / "parts"):
        if folder.is_dir():
            for p in folder.glob(".*.tmp-*"):
                p.unlink(missing_ok=True)


def remove_stale(out: Path, keep: set[str], suffix: str) -> None:
    """Shards and parts from an earlier plan (other grouping or format) are removed: every
    ``shard-*`` not named in `keep` (shard names without suffix) or not ending in
    `suffix`."""
    for p in list(out.glob("shard-*")) + list((out / "parts").glob("shard-*.json")):
        name = p.name.split(".")[0]
        if name not in keep or (p.parent == out and p.suffix != suffix):
            p.unlink(missing_ok=True)
