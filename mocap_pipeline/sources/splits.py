"""Split tables: which AMASS subsets are train, val and test (both releases' names),
whether an archive's folders look like the subsets the table knows, and whether one file
is an input of two splits (``split_overlap``: a run refuses that)."""

from __future__ import annotations

import os
import stat
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from ..errors import ConfigError
from ..files import open_regular, sha256_stream
from ..strict_yaml import check_keys, read_mapping

#: the shipped tables (``amass``, ``uplift_paper``, ``uplift_paper_all``)
SPLITS_DIR = Path(__file__).resolve().parents[1] / "data" / "splits"
#: the "split" of a subset that a table with ``default: skip`` does not name
SKIP = "skip"
#: how the skip reason of such a file begins (runs do not count these as failures)
NOT_IN_TABLE = "not in the split table"


def load_split_table(spec: str | dict[str, Any], source: str = "") -> dict[str, Any]:
    """A split table from a shipped name (``amass``, ``uplift_paper``, ...), a YAML path, or
    a mapping with keys ``aliases``, ``train``, ``val``, ``test``, ``default`` (the split
    of unlisted subsets: ``train``, ``val``, ``test`` or ``skip``)."""
    where = source or "config"
    named = isinstance(spec, str)
    if named:
        shipped = SPLITS_DIR / f"{spec}.yaml"
        path = shipped if shipped.is_file() else Path(source).parent / spec if source else \
            Path(spec)
        if not path.is_file():
            raise ConfigError(f"{where}: key 'splits' = {spec!r} is neither a shipped table "
                              f"({', '.join(p.stem for p in SPLITS_DIR.glob('*.yaml'))})"
                              " nor a YAML file")
        spec = read_mapping(path, empty_ok=True)
        where = str(path)
    check_keys(spec, ("aliases", "train", "val", "test", "default", "name"), where, "splits.")
    for k in ("train", "val", "test"):
        if not isinstance(spec.get(k) or [], list):
            raise ConfigError(f"{where}: key 'splits.{k}' must be a list of subset names")
    if spec.get("default", "train") not in ("train", "val", "test", SKIP):
        raise ConfigError(f"{where}: key 'splits.default' must be train, val, test or skip")
    table = dict(spec)
    table.setdefault("name", Path(where).stem if named else "of the config")
    return table


def assign_split(subset: str, splits: Mapping | None) -> str:
    """Split of a subset from a table ``{"aliases": {old: new}, "val": [...], "test": [...],
    "default": "train"}``; names are compared after mapping through the aliases, so both
    releases' names (``MPI_HDM05`` / ``HDM05``) land in the same split. Returns ``SKIP``
    for an unlisted subset of a table whose default is ``skip``."""
    if not splits:
        return "train"
    aliases = {k.lower(): v.lower() for k, v in (splits.get("aliases") or {}).items()}
    canon = aliases.get(subset.lower(), subset.lower())
    for name in ("train", "val", "test"):
        members = {aliases.get(s.lower(), s.lower()) for s in (splits.get(name) or [])}
        if canon in members:
            return name
    return str(splits.get("default", "train"))


def split_of_input(relpath: str, splits: Mapping | None) -> str:
    """The split of an input from its subset (the first component of its path relative to
    the archive root; none for a file at the root)."""
    return assign_split(relpath.split("/", 1)[0] if "/" in relpath else "", splits)


def skip_reason(subset: str, splits: Mapping) -> str:
    """The manifest reason of a file whose subset a ``default: skip`` table leaves out."""
    return (f"{NOT_IN_TABLE} {splits.get('name', '')!s}: subset {subset or '(none)'!r} is "
            "unused by it (add the subset to a split of your own table to convert it)")


def _canonical(name: str, splits: Mapping) -> str:
    aliases = {k.lower(): v.lower() for k, v in (splits.get("aliases") or {}).items()}
    return aliases.get(name.lower(), name.lower())


def split_problems(root: str | Path, relpaths: list[str], splits: Mapping | None) -> list[str]:
    """Signs that `root` is not the level where the archive's subsets start, or that a
    split the table fills gets no input at all: one warning line each (empty: none).

    The table's names (``train``, ``val``, ``test`` and the aliases) are what an archive at
    the right level has as its first folders; one level too high, they are the second
    folders; one level too deep, the root itself is one of them."""
    if not splits:
        return []
    root = Path(root)
    known = {_canonical(s, splits) for key in ("train", "val", "test")
             for s in splits.get(key) or []}
    known |= {_canonical(s, splits) for s in (splits.get("aliases") or {})}
    firsts = sorted({r.split("/")[0] for r in relpaths if "/" in r})
    if known and firsts and not any(_canonical(f, splits) in known for f in firsts):
        seconds = {r.split("/")[0]: r.split("/")[1] for r in relpaths if r.count("/") >= 2
                   if _canonical(r.split("/")[1], splits) in known}
        if seconds:
            hint = "it seems to start one level deeper, at " + ", ".join(
                str(root / f) for f in sorted(seconds))
        elif _canonical(root.name, splits) in known:
            hint = f"it seems to start one level higher, at {root.parent}"
        else:
            hint = "pass the folder that holds the subsets (ACCAD, CMU, ...) as --input"
        default = splits.get("default", "train")
        return [f"{root}: no subset folder ({', '.join(firsts[:5])}"
                f"{', ...' if len(firsts) > 5 else ''}) is named in the split table, so "
                f"every clip would be in '{default}': {hint}"]
    problems = []
    present = {_canonical(f, splits) for f in firsts}
    for key in ("train", "val", "test"):
        named = [s for s in splits.get(key) or []]
        if named and not present & {_canonical(s, splits) for s in named}:
            problems.append(f"{root}: split '{key}' gets no input: none of the subsets the "
                            f"table names for it ({', '.join(named[:6])}"
                            f"{', ...' if len(named) > 6 else ''}) is in the archive")
    return problems


def split_overlap(root: str | Path, relpaths: Sequence[str], splits: Mapping | None
                  ) -> str | None:
    """One line naming a file that is an input of two splits (under subsets of different
    splits: a symlink or hard link to one file, or a copy of its bytes), both splits and
    the fix; None when there is none. One motion in train and val would make the
    validation score a training score.

    Files are compared by identity (device and inode: links share them) and, among files
    of one size in different splits, by sha256 (copies). What cannot be looked at is left
    to the reader, which accounts for it.

    Parameters
    ----------
    root : str or Path, the archive root
    relpaths : sequence of str, the inputs that will be read (POSIX paths under `root`)
    splits : mapping or None, the split table (``load_split_table``)
    """
    root = Path(root)
    owner: dict[tuple[int, int], tuple[str, str]] = {}
    by_size: dict[int, list[tuple[str, str]]] = {}
    for rel in sorted(relpaths):
        split = split_of_input(rel, splits)
        if split == SKIP:
            continue
        try:
            info = os.stat(root / rel)
        except OSError:
            continue
        if not stat.S_ISREG(info.st_mode):
            continue
        first = owner.setdefault((info.st_dev, info.st_ino), (rel, split))
        if first[1] != split:
            return _overlap_line(root, first, (rel, split), "the same file", splits)
        by_size.setdefault(info.st_size, []).append((rel, split))
    for _, group in sorted(by_size.items()):
        if len({split for _, split in group}) < 2:
            continue
        by_hash: dict[str, tuple[str, str]] = {}
        for rel, split in group:
            digest = _sha256_or_none(root / rel)
            first = by_hash.setdefault(digest, (rel, split)) if digest else (rel, split)
            if first[1] != split:
                return _overlap_line(root, first, (rel, split), "copies of the same bytes",
                                     splits)
    return None


def _sha256_or_none(path: Path) -> str | None:
    """sha256 of a regular file (never blocking on another kind), None if unreadable."""
    try:
        with open_regular(path) as stream:
            return sha256_stream(stream)[0]
    except OSError:
        return None


def _overlap_line(root: Path, first: tuple[str, str], second: tuple[str, str], how: str,
                  splits: Mapping | None) -> str:
    table = (splits or {}).get("name", "")
    return (f"{root}: {first[0]} ({first[1]}) and {second[0]} ({second[1]}) are {how}: one "
            f"motion would be in both splits; remove one of them, or give both subsets one "
            f"split in the split table {table} (key 'splits')")
