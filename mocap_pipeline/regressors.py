"""Joint sets and joint regressors: which 3D joints a corpus holds and how the body gives them.

A regressor maps a posed body (vertices and skeleton joints in the same frame, translation
included, metres) to the J target joints of a joint set:

    joint_j = sum_v vertex_weights[j, v] vertex_v + sum_k kinematic_weights[j, k] skeleton_k

The weights of a row are non-negative and sum to about 1, so a regressor commutes with
rigid motions of the whole body.

Shipped data lives in the repository's top-level ``regressors/`` folder (see its README):

- ``joint_sets/<name>.yaml``: ``h36m17``, ``mpi_inf_3dhp17``, ``smpl24``;
- ``<name>_<topology>.yaml`` (+ ``.npz`` of the same stem for dense matrices): the regressor
  called ``<name>`` for one mesh topology (``smpl`` = the real SMPL / SMPL-H mesh,
  ``smplx`` = the real SMPL-X mesh, ``synthetic_smpl`` / ``synthetic_smplx`` = the project's
  synthetic stand-ins); ``load_regressor("h36m17", model)`` picks the topology of `model`;
- ``topologies.yaml``: how a body model's topology is recognised.

``load_regressor`` runs ``check_regressor``, which also catches mirrored legs or arms (the
SPIN copy of the Human3.6M regressor has rows 1-3 and 4-6 swapped) and prints the
``row_order`` that fixes them.
"""

from __future__ import annotations

import os
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import yaml

from .errors import ConfigError

if TYPE_CHECKING:
    from .body.model import BodyModel

def _shipped_dir() -> Path:
    """$MOCAP_PIPELINE_REGRESSORS, else the source tree's top-level ``regressors/``, else
    the copy a wheel installs as ``mocap_pipeline/regressor_data``."""
    if os.environ.get("MOCAP_PIPELINE_REGRESSORS"):
        return Path(os.environ["MOCAP_PIPELINE_REGRESSORS"])
    tree = Path(__file__).resolve().parents[1] / "regressors"
    return tree if tree.is_dir() else Path(__file__).resolve().parent / "regressor_data"


#: the shipped regressor folder (see _shipped_dir)
REGRESSOR_DIR = _shipped_dir()
JOINT_SET_DIR = REGRESSOR_DIR / "joint_sets"
TOPOLOGY_FILE = REGRESSOR_DIR / "topologies.yaml"
#: allowed distance of a row's weight sum (vertex + kinematic) from 1
DEFAULT_TOLERANCE = 1e-2
_MATRIX_SUFFIXES = (".npy", ".npz")
_YAML_SUFFIXES = (".yaml", ".yml")
_ZIP_STAMP = (1980, 1, 1, 0, 0, 0)  # fixed zip member time: rebuilt files keep their bytes

# --------------------------------------------------------------------------- skeleton names

_BODY22 = (
    "pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2",
    "left_ankle", "right_ankle", "spine3", "left_foot", "right_foot", "neck", "left_collar",
    "right_collar", "head", "left_shoulder", "right_shoulder", "left_elbow", "right_elbow",
    "left_wrist", "right_wrist",
)
_FINGERS = ("index", "middle", "pinky", "ring", "thumb")
#: other spellings of skeleton joints (smplx's SMPL-X names)
_ALIASES = {"left_eye_smplhf": "left_eye", "right_eye_smplhf": "right_eye"}


def _hand(side: str) -> tuple[str, ...]:
    return tuple(f"{side}_{f}{i}" for f in _FINGERS for i in (1, 2, 3))


def kinematic_names(model_type: str) -> list[str]:
    """Skeleton joint names (K,) of a model type in file order (K = 24, 52 or 55)."""
    hands = _hand("left") + _hand("right")
    table = {
        "smpl": _BODY22 + ("left_hand", "right_hand"),
        "smplh": _BODY22 + hands,
        "smplx": _BODY22 + ("jaw", "left_eye", "right_eye") + hands,
    }
    if model_type not in table:
        raise ConfigError(f"unknown body model type {model_type!r} (smpl, smplh or smplx)")
    return list(table[model_type])


# --------------------------------------------------------------------------- YAML helpers


def _read_yaml(path: Path) -> dict:
    """A YAML file's top-level mapping; errors name the file."""
    try:
        data = yaml.safe_load(path.read_text())
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read ({exc})") from None
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: invalid YAML ({exc})") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping of keys at the top level")
    return data


def _check_keys(data: dict, allowed: tuple[str, ...], where: str) -> None:
    unknown = sorted(str(k) for k in data if k not in allowed)
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {', '.join(unknown)}; "
                          f"allowed: {', '.join(allowed)}")


def _int_list(value, where: str) -> list[int]:
    if not isinstance(value, list) or not all(
            isinstance(v, int) and not isinstance(v, bool) for v in value):
        raise ConfigError(f"{where}: expected a list of integers, got {value!r}")
    return list(value)


def _number(value, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{where}: expected a number, got {value!r}")
    return float(value)


def _text(value, where: str) -> str:
    if not isinstance(value, str):
        raise ConfigError(f"{where}: expected text, got {value!r}")
    return value


def _flag(value, where: str) -> bool:
    if not isinstance(value, bool):
        raise ConfigError(f"{where}: expected true or false, got {value!r}")
    return value


# --------------------------------------------------------------------------- joint sets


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
    _check_keys(data, _JOINT_SET_KEYS, where)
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
        name=_text(data.get("name", Path(where).stem), f"{where}: key 'name'"),
        names=list(names),
        parents=_int_list(data["parents"], f"{where}: key 'parents'"),
        root=root,
        flip_left=_int_list(data["flip_left"], f"{where}: key 'flip_left'"),
        flip_right=_int_list(data["flip_right"], f"{where}: key 'flip_right'"),
        description=_text(data.get("description", ""), f"{where}: key 'description'"),
    )
    validate_joint_set(js, where)
    return js


def shipped_joint_sets() -> list[str]:
    """Names of the joint sets in ``regressors/joint_sets/``."""
    return sorted(p.stem for p in JOINT_SET_DIR.glob("*.yaml"))


def load_joint_set(name_or_path: str | Path | JointSet) -> JointSet:
    """A shipped joint set by name (``h36m17``) or a user's YAML file by path."""
    if isinstance(name_or_path, JointSet):
        return name_or_path
    text = str(name_or_path)
    path = Path(text)
    if path.suffix not in _YAML_SUFFIXES and os.sep not in text and "/" not in text:
        path = JOINT_SET_DIR / f"{text}.yaml"
        if not path.is_file():
            raise ConfigError(f"unknown joint set {text!r}; shipped: "
                              f"{', '.join(shipped_joint_sets())}, or give a YAML file path")
    if not path.is_file():
        raise ConfigError(f"{path}: joint-set file not found")
    return joint_set_from_dict(_read_yaml(path), str(path))


def kinematic_joint_set(model_type: str) -> JointSet:
    """The full skeleton of a model type as a joint set (SMPL 24, SMPL-H 52, SMPL-X 55)."""
    names = kinematic_names(model_type)
    parents = [-1] * len(names)
    for j, n in enumerate(names):
        parents[j] = _kinematic_parent(n, names)
    left = [j for j, n in enumerate(names) if n.startswith("left_")]
    right = [names.index("right_" + names[j][5:]) for j in left]
    js = JointSet(f"{model_type}{len(names)}", names, parents, 0, left, right,
                  f"the {model_type} model's own skeleton joints")
    validate_joint_set(js, js.name)
    return js


def _kinematic_parent(name: str, names: list[str]) -> int:
    """Parent index by the SMPL-family tree (hands and faces hang off wrists and head)."""
    body_parents = (-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19)
    if name in _BODY22:
        return body_parents[_BODY22.index(name)]
    if name in ("jaw", "left_eye", "right_eye"):
        return names.index("head")
    side, rest = name.split("_", 1)
    if rest == "hand" or rest.endswith("1"):
        return names.index(f"{side}_wrist")
    return names.index(f"{name[:-1]}{int(name[-1]) - 1}")


# --------------------------------------------------------------------------- regressors


@dataclass
class Regressor:
    """Target joints as weighted sums of posed vertices and posed skeleton joints.

    vertex_weights: (J, V) float64 dense, non-negative.
    kinematic_weights: (J, K) float64 over the body model's skeleton joints, or None.
    source: where it came from (a file path, ``kinematic`` or ``array``), for messages.
    approximate: True for hand-made stand-ins of a fitted regressor.
    row_order: the row remap already applied to the file's matrix (None: identity).
    sidecar: the YAML beside a matrix file (where a ``row_order`` fix goes), or None.
    topology: the mesh topology the file declares, or None.
    tolerance: the file's own ``row_sum_tolerance`` (overrides the caller's), or None.
    """

    name: str
    joint_set: JointSet
    vertex_weights: np.ndarray
    kinematic_weights: np.ndarray | None
    source: str
    approximate: bool
    description: str = ""
    row_order: list[int] | None = None
    sidecar: str | None = None
    topology: str | None = None
    tolerance: float | None = None

    @property
    def num_joints(self) -> int:
        return int(self.vertex_weights.shape[0])


def evaluate(regressor: Regressor, vertices: np.ndarray,
             skeleton_joints: np.ndarray | None = None) -> np.ndarray:
    """Reference evaluation: vertices (T, V, 3) and skeleton joints (T, K, 3) in metres
    (same frame) to target joints (T, J, 3). `skeleton_joints` may be None when the
    regressor has no kinematic weights."""
    out = np.einsum("jv,tvc->tjc", regressor.vertex_weights, vertices)
    kw = regressor.kinematic_weights
    if kw is not None and np.any(kw):
        if skeleton_joints is None:
            raise ValueError(f"regressor {regressor.name} mixes skeleton joints: pass them")
        out = out + np.einsum("jk,tkc->tjc", kw, skeleton_joints)
    return out


# --------------------------------------------------------------------------- topologies


def _topology_table() -> dict:
    if not TOPOLOGY_FILE.is_file():
        raise ConfigError(f"{TOPOLOGY_FILE}: shipped topology table missing (reinstall, or "
                          "run regressors/build_synthetic.py)")
    return _read_yaml(TOPOLOGY_FILE)


def detect_topology(body_model: BodyModel) -> str:
    """Name of the shipped mesh topology `body_model` has (``smpl``, ``synthetic_smpl``, ...).

    Topologies with probe vertices (the synthetic meshes) match when those vertices sit,
    relative to the rest pelvis joint and up to a per-axis scale (the genders), where the
    table says; otherwise the vertex count decides (real SMPL / SMPL-H or SMPL-X)."""
    v = body_model.num_vertices
    table = _topology_table()
    fallback = None
    for name, entry in table.items():
        if entry.get("num_vertices") != v:
            continue
        if "probes" not in entry:
            fallback = fallback or name
        elif _probes_match(body_model, entry["probes"], entry.get("tolerance_m", 0.005)):
            return name
    if fallback is None:
        raise ConfigError(f"{body_model.path}: no shipped regressor fits a mesh of {v} vertices "
                          "(known: " + ", ".join(f"{k} = {e.get('num_vertices')}"
                                                 for k, e in table.items())
                          + "); give a regressor file of your own or use 'kinematic'")
    return fallback


def _probes_match(body_model, probes: dict, tolerance_m: float) -> bool:
    ids = np.asarray(probes["ids"], dtype=np.int64)
    ref = np.asarray(probes["offsets"], dtype=np.float64)
    if ids.max() >= body_model.num_vertices:
        return False
    rel = body_model.v_template[ids] - body_model.rest_joints()[0]
    scale = (rel * ref).sum(0) / np.maximum((ref * ref).sum(0), 1e-12)
    if np.any(scale < 0.8) or np.any(scale > 1.25):
        return False
    return float(np.sqrt(((rel - scale * ref) ** 2).sum(1).mean())) < tolerance_m


def shipped_regressors(topology: str | None = None) -> list[str]:
    """Shipped regressor file stems, or the regressor names of one topology."""
    stems = sorted(p.stem for p in REGRESSOR_DIR.glob("*.yaml") if p.name != TOPOLOGY_FILE.name)
    if topology is None:
        return stems
    suffix = f"_{topology}"
    return [s[: -len(suffix)] for s in stems if s.endswith(suffix)
            and not s[: -len(suffix)].endswith("_synthetic")]


# --------------------------------------------------------------------------- loading


def load_regressor(spec: str | Path | np.ndarray | Regressor, body_model: BodyModel,
                   joint_set: str | Path | JointSet | None = None,
                   tolerance: float = DEFAULT_TOLERANCE) -> Regressor:
    """Build and check a regressor for `body_model`.

    spec is one of:
    - a shipped name (``h36m17``, ``mpi_inf_3dhp17``): ``regressors/<name>_<topology>.yaml``
      for the model's topology; a full stem (``h36m17_smpl``) names one file;
    - a path to a dense (J, V) matrix ``.npy`` / ``.npz`` with an optional YAML of the
      same stem beside it (``joint_set``, ``row_order``, ``approximate``, ``description``);
    - a path to a YAML file: a sparse hand-annotated regressor (key ``joints``) or the
      sidecar of a matrix of the same stem;
    - ``"kinematic"``: the model's own skeleton joints (default joint set ``smpl24``);
    - a (J, V) numpy array, with `joint_set` naming its rows;
    - a Regressor (only checked).
    joint_set: required for arrays; for files it must agree with the file's ``joint_set``.
    tolerance: allowed |row sum - 1| (a file's ``row_sum_tolerance`` key overrides it).
    Raises ConfigError naming the file and the fix.
    """
    if isinstance(spec, Regressor):
        reg = spec
    elif isinstance(spec, np.ndarray):
        reg = _from_array(spec, joint_set)
    elif str(spec) == "kinematic":
        reg = _from_skeleton(body_model, joint_set)
    else:
        reg = _from_file(_resolve(spec, body_model), body_model, joint_set)
    if reg.topology is not None:
        _check_topology(reg, body_model)
    check_regressor(reg, body_model, tolerance if reg.tolerance is None else reg.tolerance)
    return reg


def _resolve(spec, body_model) -> Path:
    """The file a string spec names: an existing path, a shipped stem, or name + topology."""
    text = str(spec)
    path = Path(text)
    if path.suffix in _MATRIX_SUFFIXES + _YAML_SUFFIXES or path.exists():
        if not path.is_file():
            raise ConfigError(f"{path}: regressor file not found")
        return path
    stem = REGRESSOR_DIR / f"{text}.yaml"
    if stem.is_file():
        return stem
    topology = detect_topology(body_model)
    named = REGRESSOR_DIR / f"{text}_{topology}.yaml"
    if not named.is_file():
        raise ConfigError(
            f"no shipped regressor {text!r} for the {topology} mesh of {body_model.path}; "
            f"shipped for it: {', '.join(shipped_regressors(topology)) or 'none'} "
            "(or give a file path, or 'kinematic')")
    return named


def _pick_joint_set(declared, given, where: str) -> JointSet:
    """The joint set from the file (`declared`; a YAML path in it is relative to the file)
    and/or the caller (`given`); when both are there they must agree."""
    if declared is None and given is None:
        raise ConfigError(f"{where}: which joint set are the rows? Write `joint_set: h36m17` "
                          "(or another set) in the YAML beside the matrix, or pass joint_set")
    if isinstance(declared, str) and declared.endswith(_YAML_SUFFIXES):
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


def _from_array(array: np.ndarray, joint_set) -> Regressor:
    if joint_set is None:
        raise ConfigError("an in-memory regressor array needs joint_set naming its rows")
    js = load_joint_set(joint_set)
    vw = np.array(array, dtype=np.float64)
    return Regressor(f"array:{js.name}", js, vw, None, "array", False)


def _from_skeleton(body_model, joint_set) -> Regressor:
    """One-hot rows on the model's skeleton; SMPL's hand joints map to SMPL-H/X middle1."""
    js = load_joint_set("smpl24" if joint_set is None else joint_set)
    names = kinematic_names(body_model.model_type)
    kw = np.zeros((js.num_joints, body_model.num_joints))
    approximate = False
    for j, name in enumerate(js.names):
        target = _ALIASES.get(name, name)
        if target not in names and target.endswith("_hand"):
            target, approximate = target.replace("_hand", "_middle1"), True
        if target not in names:
            raise ConfigError(f"kinematic regressor: joint {name!r} of set {js.name} is not a "
                              f"skeleton joint of the {body_model.model_type} model "
                              f"(joints: {', '.join(names)})")
        kw[j, names.index(target)] = 1.0
    vw = np.zeros((js.num_joints, body_model.num_vertices))
    desc = "the body model's own skeleton joints"
    if approximate:
        desc += "; SMPL's hand joints taken as the middle-finger base (middle1)"
    return Regressor(f"kinematic:{js.name}", js, vw, kw, "kinematic", approximate, desc)


def _from_file(path: Path, body_model, joint_set) -> Regressor:
    if path.suffix in _YAML_SUFFIXES:
        data = _read_yaml(path)
        if "joints" in data:
            return _from_sparse(path, data, body_model, joint_set)
        matrix = _beside(path, _MATRIX_SUFFIXES)
        if matrix is None:
            raise ConfigError(f"{path}: neither a sparse regressor (no key 'joints') nor "
                              f"beside a matrix {path.stem}.npz / {path.stem}.npy")
        return _from_matrix(matrix, path, joint_set)
    return _from_matrix(path, _beside(path, _YAML_SUFFIXES), joint_set)


def _beside(path: Path, suffixes: tuple[str, ...]) -> Path | None:
    for s in suffixes:
        p = path.with_suffix(s)
        if p.is_file():
            return p
    return None


_SIDECAR_KEYS = ("name", "joint_set", "row_order", "approximate", "description", "source",
                 "topology", "num_vertices", "row_sum_tolerance", "fit")


def _from_matrix(path: Path, sidecar: Path | None, joint_set) -> Regressor:
    """A dense (or stored-sparse) matrix file plus the YAML beside it."""
    meta = _read_yaml(sidecar) if sidecar is not None else {}
    where = str(sidecar or path)
    _check_keys(meta, _SIDECAR_KEYS, where)
    js = _pick_joint_set(meta.get("joint_set"), joint_set, where)
    matrix = read_matrix(path)
    row_order = None
    if "row_order" in meta:
        row_order = _int_list(meta["row_order"], f"{where}: key 'row_order'")
        matrix = _apply_row_order(matrix, row_order, js, where)
    if matrix.shape[0] != js.num_joints:
        raise ConfigError(f"{path}: matrix has {matrix.shape[0]} rows but joint set {js.name} "
                          f"has {js.num_joints} joints; select rows with `row_order: [...]` "
                          f"in {path.with_suffix('.yaml')}")
    return Regressor(
        name=_text(meta.get("name", path.stem), f"{where}: key 'name'"), joint_set=js,
        vertex_weights=matrix, kinematic_weights=None, source=str(path),
        approximate=_flag(meta.get("approximate", False), f"{where}: key 'approximate'"),
        description=_text(meta.get("description", ""), f"{where}: key 'description'"),
        row_order=row_order, sidecar=str(sidecar) if sidecar else None,
        topology=_optional_text(meta, "topology", where), tolerance=_tolerance(meta, where))


def _apply_row_order(matrix: np.ndarray, order: list[int], js: JointSet, where: str):
    n = matrix.shape[0]
    if len(order) != js.num_joints:
        raise ConfigError(f"{where}: key 'row_order' has {len(order)} entries; joint set "
                          f"{js.name} has {js.num_joints} joints")
    bad = [i for i in order if not 0 <= i < n]
    if bad or len(set(order)) != len(order):
        raise ConfigError(f"{where}: key 'row_order' must pick distinct rows 0..{n - 1} of the "
                          f"matrix, got {order}")
    return matrix[order]


def read_matrix(path: Path) -> np.ndarray:
    """(J, V) float64 from ``.npy``, a dense ``.npz`` (its one array, or ``weights`` /
    ``J_regressor`` / ``regressor``) or a sparse ``.npz`` (scipy's save_npz layouts coo,
    csr, csc: arrays ``data``, ``shape`` and ``row``/``col`` or ``indices``/``indptr``)."""
    try:
        if path.suffix == ".npy":
            m = np.load(path, allow_pickle=False)
        else:
            with np.load(path, allow_pickle=False) as z:
                m = _matrix_from_npz({k: z[k] for k in z.files}, path)
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise ConfigError(f"{path}: unreadable regressor matrix ({exc})") from None
    if m.ndim != 2 or not np.issubdtype(m.dtype, np.number):
        raise ConfigError(f"{path}: regressor must be a numeric (J, V) matrix, got shape "
                          f"{m.shape} {m.dtype}")
    m = m.astype(np.float64)
    if not np.isfinite(m).all():
        raise ConfigError(f"{path}: regressor holds NaN or inf")
    return m


def _matrix_from_npz(arrays: dict, path: Path) -> np.ndarray:
    keys = set(arrays)
    if {"data", "shape"} <= keys and ({"row", "col"} <= keys or {"indices", "indptr"} <= keys):
        return _dense_from_sparse(arrays, path)
    for k in ("weights", "J_regressor", "regressor"):
        if k in keys:
            return arrays[k]
    if len(keys) == 1:
        return arrays[keys.pop()]
    raise ConfigError(f"{path}: which array is the regressor? found {', '.join(sorted(keys))}; "
                      "name it 'weights'")


def _dense_from_sparse(a: dict, path: Path) -> np.ndarray:
    shape = tuple(int(s) for s in a["shape"])
    out = np.zeros(shape, dtype=np.float64)
    data = a["data"].astype(np.float64)
    if "row" in a:
        rows, cols = a["row"].astype(np.int64), a["col"].astype(np.int64)
    else:
        fmt = a["format"].item() if "format" in a else b"csr"
        fmt = fmt.decode() if isinstance(fmt, bytes) else str(fmt)
        ptr, idx = a["indptr"].astype(np.int64), a["indices"].astype(np.int64)
        major = np.repeat(np.arange(len(ptr) - 1), np.diff(ptr))
        rows, cols = (major, idx) if fmt == "csr" else (idx, major)
    if rows.size and (rows.max() >= shape[0] or cols.max() >= shape[1] or min(rows.min(),
                                                                              cols.min()) < 0):
        raise ConfigError(f"{path}: sparse regressor indices exceed its shape {shape}")
    np.add.at(out, (rows, cols), data)
    return out


def write_matrix_npz(path: str | Path, weights: np.ndarray, sparse: bool = False) -> Path:
    """Write a (J, V) matrix as ``.npz`` with fixed zip time stamps (same bytes each time).

    sparse=False: one dense array ``weights``; True: scipy's coo layout (``row``, ``col``,
    ``data``, ``shape``, ``format``), readable by ``scipy.sparse.load_npz`` too."""
    path = Path(path)
    w = np.asarray(weights, dtype=np.float64)
    if sparse:
        rows, cols = np.nonzero(w)
        arrays = {"row": rows.astype(np.int32), "col": cols.astype(np.int32),
                  "data": w[rows, cols], "shape": np.array(w.shape, dtype=np.int64),
                  "format": np.array(b"coo")}
    else:
        arrays = {"weights": w}
    path.parent.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for key, value in arrays.items():
            info = zipfile.ZipInfo(f"{key}.npy", date_time=_ZIP_STAMP)
            info.compress_type = zipfile.ZIP_DEFLATED
            with zf.open(info, "w") as fid:
                np.lib.format.write_array(fid, value, allow_pickle=False)
    return path


# --------------------------------------------------------------------------- sparse YAML

_SPARSE_KEYS = ("name", "joint_set", "topology", "num_vertices", "approximate",
                "description", "source", "row_sum_tolerance", "joints")
_ROW_KEYS = ("vertices", "weights", "kinematic", "note")


def _from_sparse(path: Path, data: dict, body_model, joint_set) -> Regressor:
    """A hand-annotated regressor: per joint ``vertices`` + ``weights`` and/or
    ``kinematic: {skeleton joint name or index: weight}``."""
    where = str(path)
    _check_keys(data, _SPARSE_KEYS, where)
    js = _pick_joint_set(data.get("joint_set"), joint_set, where)
    v = body_model.num_vertices
    declared_v = data.get("num_vertices")
    if declared_v is not None and declared_v != v:
        raise ConfigError(f"{path}: regressor is for a mesh of {declared_v} vertices but body "
                          f"model {body_model.path} has {v}")
    rows = data["joints"]
    if not isinstance(rows, dict):
        raise ConfigError(f"{where}: key 'joints' must map joint names to their weights")
    unknown = [str(k) for k in rows if k not in js.names]
    missing = [n for n in js.names if n not in rows]
    if unknown or missing:
        raise ConfigError(f"{where}: key 'joints' must list the joints of set {js.name}: "
                          + (f"unknown {', '.join(unknown)}; " if unknown else "")
                          + (f"missing {', '.join(missing)}; " if missing else "")
                          + f"expected {', '.join(js.names)}")
    vw = np.zeros((js.num_joints, v))
    kw = np.zeros((js.num_joints, body_model.num_joints))
    names = kinematic_names(body_model.model_type)
    for j, name in enumerate(js.names):
        _sparse_row(rows[name], f"{where}: joints.{name}", vw[j], kw[j], names, v)
    return Regressor(
        name=_text(data.get("name", path.stem), f"{where}: key 'name'"), joint_set=js,
        vertex_weights=vw, kinematic_weights=kw if kw.any() else None, source=where,
        approximate=_flag(data.get("approximate", False), f"{where}: key 'approximate'"),
        description=_text(data.get("description", ""), f"{where}: key 'description'"),
        topology=_optional_text(data, "topology", where), tolerance=_tolerance(data, where))


def _optional_text(meta: dict, key: str, where: str) -> str | None:
    return None if key not in meta else _text(meta[key], f"{where}: key '{key}'")


def _tolerance(meta: dict, where: str) -> float | None:
    if "row_sum_tolerance" not in meta:
        return None
    tol = _number(meta["row_sum_tolerance"], f"{where}: key 'row_sum_tolerance'")
    if tol < 0:
        raise ConfigError(f"{where}: key 'row_sum_tolerance' must be >= 0, got {tol}")
    return tol


def _sparse_row(entry, where: str, vrow: np.ndarray, krow: np.ndarray,
                skeleton: list[str], num_vertices: int) -> None:
    """Fill one row (in place) from its YAML entry; errors name the key and the value."""
    if not isinstance(entry, dict):
        raise ConfigError(f"{where}: expected a mapping with vertices/weights/kinematic")
    _check_keys(entry, _ROW_KEYS, where)
    if "vertices" in entry:
        ids = _int_list(entry["vertices"], f"{where}.vertices")
        for i, vid in enumerate(ids):
            if not 0 <= vid < num_vertices:
                raise ConfigError(f"{where}.vertices[{i}] = {vid} is out of range: the body "
                                  f"model has {num_vertices} vertices (0..{num_vertices - 1})")
        if "weights" in entry:
            w = [_number(x, f"{where}.weights") for x in entry["weights"]]
        elif "kinematic" not in entry:
            w = [1.0 / len(ids)] * len(ids)  # plain average of the listed vertices
        else:
            raise ConfigError(f"{where}: with 'kinematic' also present, list 'weights'")
        if len(w) != len(ids):
            raise ConfigError(f"{where}: {len(ids)} vertices but {len(w)} weights")
        for i, x in enumerate(w):
            if x < 0:
                raise ConfigError(f"{where}.weights[{i}] = {x} is negative; weights must be >= 0")
        np.add.at(vrow, ids, w)
    elif "weights" in entry:
        raise ConfigError(f"{where}: 'weights' given without 'vertices'")
    for key, x in (entry.get("kinematic") or {}).items():
        k = _skeleton_index(key, skeleton, f"{where}.kinematic")
        x = _number(x, f"{where}.kinematic.{key}")
        if x < 0:
            raise ConfigError(f"{where}.kinematic.{key} = {x} is negative; weights must be >= 0")
        krow[k] += x


def _skeleton_index(key, skeleton: list[str], where: str) -> int:
    if isinstance(key, int) and not isinstance(key, bool):
        if not 0 <= key < len(skeleton):
            raise ConfigError(f"{where}: skeleton joint index {key} out of range 0..."
                              f"{len(skeleton) - 1}")
        return key
    name = _ALIASES.get(str(key), str(key))
    if name not in skeleton:
        raise ConfigError(f"{where}: unknown skeleton joint {key!r}; known: "
                          f"{', '.join(skeleton)}")
    return skeleton.index(name)


# --------------------------------------------------------------------------- checks


def _check_topology(reg: Regressor, body_model) -> None:
    detected = detect_topology(body_model)
    if reg.topology != detected:
        raise ConfigError(
            f"{reg.source}: regressor is for the {reg.topology} mesh but body model "
            f"{body_model.path} has the {detected} mesh; give the shipped name without the "
            f"topology (e.g. '{reg.joint_set.name}') to get the file for this model")


def check_regressor(regressor: Regressor, body_model: BodyModel,
                    tolerance: float = DEFAULT_TOLERANCE) -> None:
    """Raise ConfigError unless `regressor` fits `body_model` and looks like joints.

    Checks: shapes (J, V) / (J, K) against the model and the joint set, finite and
    non-negative weights, no empty rows, row sums within `tolerance` of 1, and that the
    set's left joints regress to the body's left side (+x) of the rest pose (and right
    ones to -x); mirrored legs or arms are reported with the ``row_order`` that fixes them."""
    _check_shapes(regressor, body_model)
    _check_values(regressor, tolerance)
    check_sides(regressor, body_model)


def _check_shapes(reg: Regressor, model) -> None:
    vw, js = reg.vertex_weights, reg.joint_set
    if vw.ndim != 2 or vw.shape[1] != model.num_vertices:
        raise ConfigError(f"{reg.source}: regressor has shape {vw.shape}, i.e. "
                          f"{vw.shape[-1]} vertices, but the {model.model_type} body model "
                          f"{model.path} has {model.num_vertices} vertices (another mesh "
                          "topology?)")
    if vw.shape[0] != js.num_joints:
        raise ConfigError(f"{reg.source}: regressor has {vw.shape[0]} rows but joint set "
                          f"{js.name} has {js.num_joints} joints")
    kw = reg.kinematic_weights
    if kw is not None and kw.shape != (js.num_joints, model.num_joints):
        raise ConfigError(f"{reg.source}: kinematic weights have shape {kw.shape}, expected "
                          f"({js.num_joints}, {model.num_joints}) for the {model.model_type} "
                          "skeleton")


def _row_label(reg: Regressor, j: int) -> str:
    return f"row {j} ({reg.joint_set.names[j]})"


def _check_values(reg: Regressor, tolerance: float) -> None:
    parts = [reg.vertex_weights]
    if reg.kinematic_weights is not None:
        parts.append(reg.kinematic_weights)
    if not all(np.isfinite(p).all() for p in parts):
        raise ConfigError(f"{reg.source}: regressor holds NaN or inf")
    for p in parts:
        neg = np.argwhere(p < 0)
        if len(neg):
            j, c = neg[0]
            raise ConfigError(f"{reg.source}: {len(neg)} negative weight(s), e.g. "
                              f"{_row_label(reg, j)} column {c} = {p[j, c]:.4g}; regressor "
                              "weights must be >= 0")
    vsum = reg.vertex_weights.sum(1)
    ksum = np.zeros_like(vsum) if reg.kinematic_weights is None else reg.kinematic_weights.sum(1)
    empty = [j for j in range(reg.num_joints) if vsum[j] == 0 and ksum[j] == 0]
    if empty:
        raise ConfigError(f"{reg.source}: empty " + ", ".join(_row_label(reg, j) for j in empty)
                          + ": every joint needs vertex or skeleton weights")
    total = vsum + ksum
    bad = np.flatnonzero(np.abs(total - 1.0) > tolerance)
    if len(bad):
        rows = ", ".join(f"{_row_label(reg, j)} sums to {total[j]:.4f}" for j in bad[:6])
        raise ConfigError(f"{reg.source}: row sums must be 1 +- {tolerance:g} (weights of a "
                          f"joint average the body): {rows}" + (" ..." if len(bad) > 6 else ""))


def check_sides(regressor: Regressor, body_model: BodyModel) -> None:
    """Left/right swap detector on the rest pose (T-pose, model frame, left side = +x).

    Each flip pair (left l, right r) must regress to x_l > pelvis > x_r. Pairs seen on the
    opposite sides are mirrored rows: the message names them and gives the row order that
    swaps them back. Pairs on one side (or on the midline) are reported as such."""
    js = regressor.joint_set
    skeleton = body_model.rest_joints()
    rest = evaluate(regressor, body_model.v_template[None], skeleton[None])[0]
    x = rest[:, 0] - skeleton[0, 0]
    swapped = [(lt, rt) for lt, rt in zip(js.flip_left, js.flip_right, strict=True)
               if x[lt] < 0 < x[rt]]
    wrong = [(lt, rt) for lt, rt in zip(js.flip_left, js.flip_right, strict=True)
             if not (x[lt] > 0 > x[rt]) and (lt, rt) not in swapped]
    if swapped:
        raise ConfigError(_swap_message(regressor, body_model, swapped, rest, skeleton))
    if wrong:
        pairs = "; ".join(f"{_row_label(regressor, lt)} at x = {x[lt]:+.3f} m and "
                          f"{_row_label(regressor, rt)} at x = {x[rt]:+.3f} m" for lt, rt in wrong)
        raise ConfigError(f"{regressor.source}: left and right joints are not on opposite "
                          f"sides of the rest pose of {body_model.path} (left joints belong at "
                          f"+x, right ones at -x, relative to the pelvis): {pairs}; the rows do "
                          f"not match joint set {js.name}")


def _swap_message(reg: Regressor, model, swapped: list[tuple[int, int]], rest: np.ndarray,
                  skeleton: np.ndarray) -> str:
    js = reg.joint_set
    perm = list(range(js.num_joints))
    for lt, rt in swapped:
        perm[lt], perm[rt] = rt, lt
    base = reg.row_order if reg.row_order is not None else list(range(js.num_joints))
    order = [base[i] for i in perm]
    names = kinematic_names(model.model_type)[:len(_BODY22)]

    def near(j: int) -> str:  # the model's own joint closest to a regressed one
        d = np.linalg.norm(skeleton[: len(names)] - rest[j], axis=1)
        return f"{100 * d.min():.1f} cm from the model's {names[int(d.argmin())]}"

    rights = ", ".join(f"{r} ({js.names[r]}, {near(r)})" for _, r in swapped)
    lefts = ", ".join(f"{lt} ({js.names[lt]}, {near(lt)})" for lt, _ in swapped)
    head = (f"{reg.source}: left/right swap: on the rest pose of {model.path} rows {rights} "
            f"lie on the body's left side (+x) and rows {lefts} on its right side (-x): the "
            "rows are mirrored (the SPIN copy of the Human3.6M regressor has its legs in this "
            "order). ")
    if reg.source == "array":
        return head + f"Fix: pass array[{perm}] instead."
    if reg.source == "kinematic" or reg.source.endswith(_YAML_SUFFIXES):
        return head + "Fix: swap the entries of those joints in the file."
    if reg.sidecar:
        return head + f"Fix: write the line `row_order: {order}` in {reg.sidecar}."
    sidecar = Path(reg.source).with_suffix(".yaml")
    return head + (f"Fix: create {sidecar} beside the matrix with the lines "
                   f"`joint_set: {js.name}` and `row_order: {order}`.")
