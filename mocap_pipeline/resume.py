"""Whether a task's part-manifest can stand for the task, or the task must be redone.

A task is not redone when its part-manifest records the same task key (config hash,
package and schema version, body models and resources, every input's size and sha256),
its recorded inputs and config hash agree with the inputs' current size and sha256 and
this config, and its shard still has the recorded sha256 and clip count. The task key
alone would trust whatever the part says of its inputs; any disagreement redoes the task
with a warning saying why.
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from enum import Enum
from pathlib import Path

from . import __version__
from .config import DATA_DIR, PipelineConfig
from .files import NotRegularFile, open_regular, sha256_file, sha256_stream
from .parts import MalformedPart, PartManifest, ShardEntry, read_part
from .records import InputRecord
from .regressors import REGRESSOR_DIR
from .shards import SCHEMA_VERSION
from .sources.amass import (
    MID_RUN,
    VANISHED_WHEN_LISTED,
    display_relpath,
    entry_problem,
    not_regular,
)


class Verdict(Enum):
    """What a task does with the part-manifest found for it."""

    NEW = "new"      # none there (or a forced run): convert, nothing to warn about
    REUSE = "reuse"  # it stands for the task: keep its shard
    REDO = "redo"    # it disagrees with the task: convert again and warn why


@dataclass(frozen=True)
class ResumeCheck:
    """The verdict on one task's part-manifest.

    Parameters
    ----------
    verdict : Verdict
        NEW, REUSE or REDO.
    part : PartManifest or None
        The part to reuse (REUSE only).
    reason : str or None
        Why the part cannot stand for the task (REDO only), one line.
    """

    verdict: Verdict
    part: PartManifest | None = None
    reason: str | None = None


def input_entry(root: Path, rel: str, follow_symlinks_outside: bool) -> InputRecord:
    """An input's record before conversion: its size and sha256 (of the same read, never
    blocking on what is not a regular file), or skipped with the reason it cannot be read
    (the record then has size 0 and no hash).

    Parameters
    ----------
    root : Path
        The archive root.
    rel : str
        The input's path relative to `root` (POSIX separators).
    follow_symlinks_outside : bool
        Whether a symlink may point outside `root` (config key).
    """
    problem = entry_problem(root, rel, follow_symlinks_outside)
    if problem is None:
        try:
            with open_regular(root / rel) as stream:
                digest, size = sha256_stream(stream)
            return InputRecord(rel, size, digest)
        except NotRegularFile as error:  # put in the file's place since it was looked at
            problem = not_regular(error.kind)
        except FileNotFoundError:
            problem = VANISHED_WHEN_LISTED
        except OSError as error:
            problem = f"cannot read the file ({error.strerror})"
    return InputRecord(display_relpath(rel), 0, "", status="skipped", reason=problem)


def task_key(cfg_sha: str, inputs: Iterable[tuple[str, int, str]], models_sha: str = "") -> str:
    """Identity of a task's result: config, versions, body models and every input's bytes.

    Parameters
    ----------
    cfg_sha : str
        ``PipelineConfig.sha256()``.
    inputs : iterable of (str, int, str)
        (relative path, bytes, sha256) of every input of the task, in plan order.
    models_sha : str
        ``models_digest`` and ``resources_digest`` of the run, concatenated.
    """
    h = hashlib.sha256(f"{cfg_sha}\0{__version__}\0{SCHEMA_VERSION}\0{models_sha}".encode())
    for rel, size, sha in inputs:
        h.update(f"\0{rel}\0{size}\0{sha}".encode())
    return h.hexdigest()


def models_digest(folder: str | Path) -> str:
    """sha256 over every body-model file (relative path, size, sha256) under `folder`."""
    folder = Path(folder)
    h = hashlib.sha256()
    if folder.is_dir():
        for p in sorted(folder.rglob("*")):
            if p.is_file() and p.suffix in (".npz", ".pkl"):
                rel = p.relative_to(folder).as_posix()
                h.update(f"{rel}\0{p.stat().st_size}\0{sha256_file(p)}\0".encode())
    return h.hexdigest()


def resources_digest(cfg: PipelineConfig) -> str:
    """sha256 over the files the config's names resolve to: every shipped regressor, joint
    set, rig and split table, and any user file named by ``regressor``, ``rig``,
    ``joint_set`` or ``splits`` (with the YAML or matrix beside it)."""
    files = [p for d in (REGRESSOR_DIR, DATA_DIR) for p in sorted(d.rglob("*"))
             if p.is_file() and p.suffix in (".yaml", ".yml", ".npz", ".npy", ".json")]
    for value in (cfg.regressor, cfg.rig, cfg.joint_set, cfg.splits):
        if isinstance(value, str) and Path(value).is_file():
            p = Path(value)
            files += [q for q in sorted(p.parent.glob(p.stem + ".*"))
                      if q.suffix in (".yaml", ".yml", ".npz", ".npy")]
    h = hashlib.sha256()
    for p in files:
        h.update(f"{p.name}\0{sha256_file(p)}\0".encode())
    return h.hexdigest()


def check_resume(part_path: Path, key: str, cfg_sha: str, entries: Sequence[InputRecord],
                 out: Path) -> ResumeCheck:
    """The verdict on the part-manifest at `part_path` for a task.

    Parameters
    ----------
    part_path : Path
        ``<out>/parts/<task>.json``.
    key : str
        The task's key now (``task_key``).
    cfg_sha : str
        This run's config hash.
    entries : sequence of InputRecord
        The task's inputs now (``input_entry``), in plan order.
    out : Path
        The corpus folder (the shard's path is relative to it).
    """
    try:
        part = read_part(part_path)
    except MalformedPart as exc:
        return ResumeCheck(Verdict.REDO, reason=str(exc))
    if part is None:
        return ResumeCheck(Verdict.NEW)
    reason = part_problem(part, key, cfg_sha, entries, out)
    if reason is None:
        return ResumeCheck(Verdict.REUSE, part=part)
    return ResumeCheck(Verdict.REDO, reason=reason)


def part_problem(part: PartManifest, key: str, cfg_sha: str, entries: Sequence[InputRecord],
                 out: Path) -> str | None:
    """Why `part` cannot stand for the task (see ``check_resume``), or None when it can."""
    if [i.relpath for i in part.inputs] != [e.relpath for e in entries]:
        return "its part-manifest lists other inputs than the plan gives this task"
    for old, now in zip(part.inputs, entries, strict=True):
        if old.status == "skipped" and (old.reason or "").startswith(MID_RUN):
            return f"input {now.relpath!r} changed or vanished while the last run read it"
        if (old.bytes, old.sha256) != (now.bytes, now.sha256):
            return (f"input {now.relpath!r} is not what its part-manifest records "
                    f"({old.bytes} bytes, sha256 {old.sha256[:12]}...; "
                    f"now {now.bytes} bytes, {now.sha256[:12] or 'unreadable'}...)")
        if now.status == "skipped" and old.status != "skipped":
            return f"input {now.relpath!r} is recorded as ok but cannot be read now"
    if part.config_sha256 not in (None, cfg_sha):  # older parts: the task key has it
        return "its part-manifest was made with another config"
    if part.task_key != key:
        return "the body models, regressors, rigs or package version changed"
    return shard_problem(part.shard, part.clips, part.frames, out)


def shard_problem(shard: ShardEntry | None, clips: int, frames: int, out: Path) -> str | None:
    """Why a part's shard entry does not match its shard file and its inputs' `clips` and
    `frames`, or None."""
    if shard is None:
        return None if clips == 0 else "its part-manifest has clips but no shard"
    p = out / shard.path
    if Path(shard.path).name != shard.path or not p.is_file():
        return f"its shard {shard.path} is missing"
    if (shard.clips, shard.frames) != (clips, frames):
        return (f"its shard entry says {shard.clips} clips / {shard.frames} frames, its "
                f"inputs {clips} / {frames}")
    if p.stat().st_size != shard.bytes or sha256_file(p) != shard.sha256:
        return f"its shard {shard.path} differs from the sha256 its part-manifest records"
    return None
