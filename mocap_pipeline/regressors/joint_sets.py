"""Joint sets: the names, tree and left-right pairs of a corpus's target joints."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import ConfigError
from ..strict_yaml import check_keys, int_list, read_mapping, text
from .shipped import JOINT_SET_DIR, YAML_SUFFIXES, shipped_joint_sets


@dataclass
class JointSet:
    """Names and tree of a target joint set.

    names: (J,) joint names; parents: (J,) parent index, -1 for the root; root: root index;
    flip_left / flip_right: equally long lists of joints that swap under a left-right
    mirror (flip_left[i] <-> flip_right[i]); left means the body's own left side.
    """

    name: str
    names: list[str]
    parents: list[int]
    root: int
    flip_left: list[int]
    flip_right: list[int]
    description: str = ""

    @property
    def num_joints(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int:
        """Position of joint `name`; ConfigError listing the names if it is unknown."""
        if name not in self.names:
            raise ConfigError(f"joint set {self.name}: no joint {name!r} "
                              f"(joints: {', '.join(self.names)})")
        return self.names.index(name)

    def flip_permutation(self) -> np.ndarray:
        """(J,) int64 p with mirrored[:, i] = joints[:, p[i]] (x negated separately)."""
        perm = np.arange(self.num_joints)
        perm[self.flip_left] = self.flip_right
        perm[self.flip_right] = self.flip_left
        return perm


_JOINT_SET_KEYS = ("name", "description", "names", "parents", "root", "flip_left",
                   "flip_right")


def validate_joint_set(js: JointSet, where: str) -> None:
    """Raise ConfigError naming `where` and the key if `js` is not a well-formed tree."""
    n = js.num_joints
    if n == 0 or len(set(js.names)) != n:
        raise ConfigError(f"{where}: key 'names' must list unique joint names")
    if len(js.parents) != n:
        raise ConfigError(f"{where}: key 'parents' has {len(js.parents)} entries for {n} "
                          "names")
    if not 0 <= js.root < n:
        raise ConfigError(f"{where}: key 'root' = {js.root} is not a joint index (0..{n - 1})")
    if js.parents[js.root] != -1:
        raise ConfigError(f"{where}: key 'parents': the root {js.root} ({js.names[js.root]}) "
                          f"must have parent -1, has {js.parents[js.root]}")
    for j, p in enumerate(js.parents):
        if j != js.root and not (0 <= p < n and p != j):
            raise ConfigError(f"{where}: key 'parents'[{j}] ({js.names[j]}) = {p}; expected "
                              f"the index of another joint (only the root has -1)")
    _check_reaches_root(js, where)
    _check_flips(js, where)


def _check_reaches_root(js: JointSet, where: str) -> None:
    for j in range(js.num_joints):
        seen, k = set(), j
        while k != js.root:
            if k in seen:
                raise ConfigError(f"{where}: key 'parents' has a cycle through joint {j} "
                                  f"({js.names[j]}); parents must form a tree rooted at "
                                  f"{js.root}")
            seen.add(k)
            k = js.parents[k]


def _check_flips(js: JointSet, where: str) -> None:
    n = js.num_joints
    if len(js.flip_left) != len(js.flip_right):
        raise ConfigError(f"{where}: keys 'flip_left' ({len(js.flip_left)} entries) and "
                          f"'flip_right' ({len(js.flip_right)}) must be equally long")
    for key, ids in (("flip_left", js.flip_left), ("flip_right", js.flip_right)):
        bad = [i for i in ids if not 0 <= i < n]
        if bad:
            raise ConfigError(f"{where}: key '{key}' has index(es) {bad} out of range 0..{n - 1}")
    both = js.flip_left + js.flip_right
    if len(set(both)) != len(both) or js.root in both:
        raise ConfigError(f"{where}: keys 'flip_left'/'flip_right' must not repeat a joint "
                          "or hold the root")


def joint_set_from_dict(data: dict, where: str) -> JointSet:
    """A validated JointSet from a parsed YAML mapping (`where` names the file in errors)."""
    check_keys(data, _JOINT_SET_KEYS, where)
    missing = [k for k in ("names", "parents", "root", "flip_left", "flip_right")
               if k not in data]
    if missing:
        raise ConfigError(f"{where}: missing key(s) {', '.join(missing)}")
    names = data["names"]
    if not isinstance(names, list) or not all(isinstance(s, str) for s in names):
        raise ConfigError(f"{where}: key 'names' must be a list of text names")
    root = data["root"]
    if isinstance(root, bool) or not isinstance(root, int):
        raise ConfigError(f"{where}: key 'root' must be an integer index, got {root!r}")
    js = JointSet(
        name=text(data.get("name", Path(where).stem), f"{where}: key 'name'"),
        names=list(names),
        parents=int_list(data["parents"], f"{where}: key 'parents'"),
        root=root,
        flip_left=int_list(data["flip_left"], f"{where}: key 'flip_left'"),
        flip_right=int_list(data["flip_right"], f"{where}: key 'flip_right'"),
        description=text(data.get("description", ""), f"{where}: key 'description'"),
    )
    validate_joint_set(js, where)
    return js


def load_joint_set(name_or_path: str | Path | JointSet) -> JointSet:
    """A shipped joint set by name (``h36m17``) or a user's YAML file by path."""
    if isinstance(name_or_path, JointSet):
        return name_or_path
    text = str(name_or_path)
    path = Path(text)
    if path.suffix not in YAML_SUFFIXES and os.sep not in text and "/" not in text:
        path = JOINT_SET_DIR / f"{text}.yaml"
        if not path.is_file():
            raise ConfigError(f"unknown joint set {text!r}; shipped: "
                              f"{', '.join(shipped_joint_sets())}, or give a YAML file path")
    if not path.is_file():
        raise ConfigError(f"{path}: joint-set file not found")
    return joint_set_from_dict(read_mapping(path), str(path))
def pick_joint_set(declared, given, where: str) -> JointSet:
    """The joint set from the file (`declared`; a YAML path in it is relative to the file)
    and/or the caller (`given`); when both are there they must agree."""
    if declared is None and given is None:
        raise ConfigError(f"{where}: which joint set are the rows? Write `joint_set: h36m17` "
                          "(or another set) in the YAML beside the matrix, or pass joint_set")
    if isinstance(declared, str) and declared.endswith(YAML_SUFFIXES):
        declared = Path(where).parent / declared
    elif declared is not None and not isinstance(declared, str):
        raise ConfigError(f"{where}: key 'joint_set' must name a joint set, got {declared!r}")
    js = load_joint_set(given if declared is None else declared)
    if declared is not None and given is not None:
        other = load_joint_set(given)
        if other.names != js.names:
            raise ConfigError(f"{where}: the file declares joint_set {js.name} but "
                              f"{other.name} was asked for")
    return js
