"""Where a corpus is written: a local folder, or a URI that pyarrow's file systems know.

Local paths and ``file://`` URIs are written in place (atomic renames). Any other URI
(``s3://bucket/corpus``, ``gs://...``, ``hdfs://...``) is built in a local staging folder
first, with the same resume logic, and each finished file is then copied up under a
temporary name and moved to its final name (a plain upload where the store has no move),
manifest last, so the remote corpus never shows a half-written shard.

The output folder itself: one run at a time holds its lock (``exclusive``); what a killed
run left (temporary files, shards of an older plan) is cleaned before a run; a folder
removed or replaced during the run stops it (``check_folder``) before anything would
recreate it or a manifest list shards that are not there.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import json
import os
import re
import secrets
from collections.abc import Iterator
from pathlib import Path
from urllib.parse import unquote, urlparse

from .errors import ConfigError, PipelineError, RunFailure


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

#: errno values of a full disk or quota, and of a folder this user may not write
_FULL = {errno.ENOSPC, errno.EDQUOT}
_DENIED = {errno.EACCES, errno.EPERM, errno.EROFS}


def output_problem(folder: str | Path) -> str | None:
    """Why the local `folder` cannot be an output folder (it, or a folder above it, is an
    existing file), or None; one line, without the fix (the caller names its option)."""
    folder = Path(folder)
    for above in (folder, *folder.parents):
        if above.exists() or above.is_symlink():
            if above.is_dir():
                return None
            if above == folder:
                return f"{folder} is an existing file, not a folder"
            return f"{folder}: {above} is an existing file, not a folder"
    return None


def make_output_folder(folder: Path, option: str = "--output") -> None:
    """Create the output folder (and its parents); ConfigError (exit 2) naming `option`
    when it cannot be one."""
    problem = output_problem(folder)
    if problem is None:
        try:
            folder.mkdir(parents=True, exist_ok=True)
            return
        except OSError as exc:
            problem = f"cannot create the folder {folder} ({exc.strerror})"
    raise ConfigError(f"{problem}; choose another {option} (a folder; it is created)")


def write_error(exc: OSError, path: Path) -> PipelineError:
    """The one-line error for `exc` raised while writing `path` into an output folder: a
    full disk or another I/O failure is a RunFailure (exit 1; finished shards are kept and
    a rerun resumes), a folder this user may not write a ConfigError (exit 2)."""
    reason = exc.strerror or str(exc).splitlines()[0]
    if exc.errno in _FULL:
        return RunFailure(f"{path}: no space left on the device of {path.parent} ({reason}); "
                          "free some space (or choose another --output), then rerun the same "
                          "command: the finished shards are kept and resumed")
    if exc.errno in _DENIED:
        return ConfigError(f"{path}: cannot write in {path.parent} ({reason}); choose a "
                           "folder you may write as --output")
    return RunFailure(f"{path}: writing failed ({reason}); check the disk of {path.parent}, "
                      "then rerun the same command to resume")


@contextlib.contextmanager
def writing(path: Path) -> Iterator[None]:
    """Turn an OSError raised while writing `path` into ``write_error`` (no traceback)."""
    try:
        yield
    except OSError as exc:
        raise write_error(exc, path) from None


#: the output folder's lock file (it holds the pid of the run writing there)
LOCK_FILE = ".mocap-pipeline.lock"


#: (device, inode) of an output folder, as ``exclusive`` found it
#: a run's token, written in its lock file: the folder is the run's while the file in it
#: holds the token (any host that sees the folder can read it; inode numbers differ
#: between hosts on a network file system)
FolderIdentity = str


@contextlib.contextmanager
def exclusive(out: Path) -> Iterator[FolderIdentity]:
    """Hold an exclusive lock on the output folder for a whole run: a second run on the
    same folder would delete the first's temporary files and mix two corpora. Yields the
    run's token (written in the lock file after the pid) for ``check_folder``."""
    import fcntl

    with _open_lock(out) as lock:
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            lock.seek(0)
            holder = (lock.read().split() or ["?"])[0]
            raise ConfigError(f"{out}: another run (pid {holder}) is writing here; wait for "
                              "it to finish or choose another --output") from None
        token = secrets.token_hex(16)
        lock.seek(0)
        lock.truncate()
        lock.write(f"{os.getpid()} {token}\n")
        lock.flush()
        try:
            yield token
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)


def _open_lock(out: Path):
    """The lock file of `out`, open for appending; ConfigError (exit 2) naming the folder
    and the fix when it cannot be (a read-only folder, a folder in the lock's place)."""
    path = out / LOCK_FILE
    try:
        return open(path, "a+")
    except OSError as exc:
        reason = exc.strerror or str(exc).splitlines()[0]
        if exc.errno in _DENIED:
            raise ConfigError(f"{out}: cannot write in the output folder ({reason}); make "
                              "it writable or choose another --output") from None
        raise ConfigError(f"{path}: cannot open the output folder's lock file ({reason}); "
                          "remove it or choose another --output") from None


def check_folder(out: Path, identity: FolderIdentity) -> None:
    """RunFailure (exit 1) when `out` is no longer the folder the run locked (its
    ``exclusive`` identity): removed, or moved away and another put in its place. What
    the run wrote went with it, so nothing more may be written (a write would recreate
    the folder) and no manifest may list those shards.

    Parameters
    ----------
    out : Path, the output folder
    identity : FolderIdentity, the token ``exclusive(out)`` yielded
    """
    try:
        same = (out / LOCK_FILE).read_text().split()[1:] == [identity]
    except (OSError, UnicodeDecodeError):
        same = False
    if not same:
        raise RunFailure(f"{out}: the output folder was removed or replaced during the run "
                         "(with the shards written there); stopped before writing more: "
                         "rerun the same command to make the corpus again")


#: the names this tool writes: shards, part-manifests and its temporary files (files.py)
_SHARD = re.compile(r"shard-\d{5}\.(parquet|h5|hdf5)")
_PART = re.compile(r"shard-\d{5}\.json")
_TEMPORARY = re.compile(r"\..+\.tmp-\d+-[0-9a-f]{8}")


def shard_files(folder: Path) -> list[Path]:
    """The files in `folder` named as this tool names shards (``shard-NNNNN.<format>``)."""
    return sorted(_own_files(folder, _SHARD))


def _own_files(folder: Path, pattern: re.Pattern) -> list[Path]:
    if not folder.is_dir():
        return []
    return [p for p in folder.iterdir() if pattern.fullmatch(p.name) and p.is_file()
            and not p.is_symlink()]


def clean_temporaries(out: Path) -> None:
    """Remove the temporary files a killed run of this tool left (their names carry its
    marker, ``.<name>.tmp-<pid>-<8 hex>``); nothing else is touched."""
    for folder in (out, out / "parts"):
        for p in _own_files(folder, _TEMPORARY):
            with writing(p):
                p.unlink(missing_ok=True)


def remove_stale(out: Path, keep: set[str], suffix: str) -> None:
    """Remove shards and part-manifests of an earlier plan (other grouping or format): files
    named as this tool names them (``shard-NNNNN.<format>``, ``parts/shard-NNNNN.json``)
    that are not in `keep` (shard names without suffix) or do not end in `suffix`. Files
    and folders of other names (``shard-notes.txt``) are never touched."""
    for p in _own_files(out, _SHARD) + _own_files(out / "parts", _PART):
        name = p.name.split(".")[0]
        if name not in keep or (p.parent == out and p.suffix != suffix):
            with writing(p):
                p.unlink(missing_ok=True)


def other_corpus(out: Path, config_sha256: str) -> str | None:
    """A one-line description when `out` holds a corpus made from another config (its
    manifest's config hash differs), else None."""
    try:
        manifest = json.loads((out / "manifest.json").read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(manifest, dict) or manifest.get("config_sha256") in (None, config_sha256):
        return None
    return (f"{out} holds a corpus made from another config (config_sha256 "
            f"{str(manifest['config_sha256'])[:12]}..., this run's {config_sha256[:12]}...)")
