"""SMPL-family body models: read model files, detect the type, and run smplx's forward pass.

Supported files:
- SMPL ``.pkl`` (official pickles with chumpy objects, read without chumpy) and ``.npz``;
- SMPL-H: AMASS's ``smplh/<gender>/model.npz`` and MANO-merged ``.pkl``;
- SMPL-X ``.npz`` (and ``.pkl``);
- DMPL files (``dmpls/<gender>/model.npz`` with ``eigvec``), attached to a SMPL/SMPL-H model.

All shape components in the file are kept (AMASS's SMPL+H has 16; smplx would cut them
to 10). Model frame: y-up, the body faces +z, its left side is +x; metres.
"""

from __future__ import annotations

import dataclasses
import re
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import BodyModelError
from ..skeleton import NUM_JOINTS
from .pickles import load_model_pickle

#: pose-blend feature count P = 9 * (K - 1) of each model type
POSE_FEATURES = {t: 9 * (k - 1) for t, k in NUM_JOINTS.items()}
GENDERS = ("male", "female", "neutral")
_REQUIRED = ("v_template", "shapedirs", "posedirs", "J_regressor", "weights", "kintree_table")


@dataclass
class BodyModel:
    """Arrays of one SMPL-family model (float64, model frame y-up, metres).

    v_template: (V, 3) rest vertices.
    shapedirs: (V, 3, S) shape blend shapes (expression components excluded).
    exprdirs: (V, 3, E) SMPL-X expression blend shapes, or None.
    posedirs: (V, 3, P) pose blend shapes, P = 9 (K - 1).
    J_regressor: (K, V) dense skeleton regressor.
    weights: (V, K) skinning weights.
    parents: (K,) int64, parents[0] == -1.
    faces: (F, 3) int64 (may be empty).
    dmpldirs: (V, 3, D) DMPL soft-tissue blend shapes, or None.
    notice: the file's ``notice`` text ("" when it has none); the project's synthetic
    stand-ins say there that they are not SMPL (see ``synthetic``).
    """

    path: str
    model_type: str
    gender: str
    v_template: np.ndarray
    shapedirs: np.ndarray
    posedirs: np.ndarray
    J_regressor: np.ndarray
    weights: np.ndarray
    parents: np.ndarray
    faces: np.ndarray
    exprdirs: np.ndarray | None = None
    dmpldirs: np.ndarray | None = None
    dmpl_path: str | None = None
    notice: str = ""

    @property
    def synthetic(self) -> bool:
        """True for the project's synthetic stand-ins (not SMPL: not for research)."""
        return "SYNTHETIC" in self.notice

    @property
    def num_betas(self) -> int:
        return int(self.shapedirs.shape[2])

    @property
    def num_vertices(self) -> int:
        return int(self.v_template.shape[0])

    @property
    def num_joints(self) -> int:
        return int(self.parents.shape[0])

    @property
    def num_dmpls(self) -> int:
        return 0 if self.dmpldirs is None else int(self.dmpldirs.shape[2])

    def rest_joints(self, betas: np.ndarray | None = None) -> np.ndarray:
        """Skeleton joints (K, 3) of the shaped rest mesh, model frame, metres."""
        v = self.v_template
        if betas is not None:
            b = np.asarray(betas, dtype=np.float64)[: self.num_betas]
            v = v + self.shapedirs[:, :, : b.shape[0]] @ b
        return self.J_regressor @ v

    def with_dmpl(self, path: str | Path) -> BodyModel:
        """A copy of this model with the DMPL blend shapes of `path` attached."""
        dirs = load_dmpl(path, self.num_vertices)
        return dataclasses.replace(self, dmpldirs=dirs, dmpl_path=str(path))


def load_body_model(
    path: str | Path,
    model_type: str | None = None,
    gender: str | None = None,
    dmpl_path: str | Path | None = None,
) -> BodyModel:
    """Read a SMPL / SMPL-H / SMPL-X model file (.npz or .pkl).

    model_type: expected type; detected from the pose blend shapes when None, and a
    mismatch is an error. gender: recorded on the model; taken from the file name or
    folder (``SMPL_MALE.npz``, ``smplh/female/model.npz``) when None.
    dmpl_path: optional DMPL file to attach.
    """
    path = Path(path)
    arrays = _read_arrays(path)
    missing = [k for k in _REQUIRED if k not in arrays]
    if missing:
        raise BodyModelError(
            f"{path}: not a SMPL-family model: missing array(s) {', '.join(missing)} "
            f"(found {', '.join(sorted(arrays)) or 'none'})"
        )
    detected = _detect_type(path, arrays)
    if model_type is not None and model_type != detected:
        raise BodyModelError(
            f"{path}: file holds a {detected} model but {model_type} was asked for "
            f"(pose blend shapes have {np.shape(arrays['posedirs'])[-1]} features)"
        )
    model = _build(path, detected, gender or _guess_gender(path), arrays)
    if dmpl_path is not None:
        model = model.with_dmpl(dmpl_path)
    return model


def _read_arrays(path: Path) -> dict[str, object]:
    if not path.is_file():
        raise BodyModelError(f"{path}: body-model file not found; check the `body_models` "
                             "folder in the pipeline config")
    if path.suffix == ".pkl":
        return load_model_pickle(path)
    if path.suffix != ".npz":
        raise BodyModelError(f"{path}: unknown body-model file type (expected .npz or .pkl)")
    out: dict[str, object] = {}
    try:
        with np.load(path, allow_pickle=False) as data:
            for k in data.files:
                try:
                    out[k] = data[k]
                except ValueError:
                    # pickled objects (SMPL-X files carry dicts such as joint2num): never
                    # unpickled; an error only if a required array is one of them
                    if k in _REQUIRED or k == "eigvec":
                        raise BodyModelError(
                            f"{path}: array '{k}' is stored as pickled Python objects, "
                            "refused; re-save it as a numeric array with numpy.savez") from None
    except (zipfile.BadZipFile, OSError, EOFError) as exc:
        raise BodyModelError(f"{path}: unreadable .npz ({exc})") from None
    return out


def _detect_type(path: Path, arrays: dict[str, object]) -> str:
    posedirs = np.asarray(arrays["posedirs"])
    pose_joints = posedirs.shape[-1] // 9 if posedirs.ndim == 3 else -1
    by_pose_joints = {k - 1: t for t, k in NUM_JOINTS.items()}
    if posedirs.ndim != 3 or posedirs.shape[-1] % 9 or pose_joints not in by_pose_joints:
        raise BodyModelError(
            f"{path}: array 'posedirs' has shape {posedirs.shape}; expected (V, 3, P) with "
            "P = 207 (SMPL), 459 (SMPL-H) or 486 (SMPL-X)"
        )
    return by_pose_joints[pose_joints]


def _guess_gender(path: Path) -> str:
    text = "/".join(part.lower() for part in path.parts[-2:])
    for g in ("female", "male", "neutral"):  # female first: 'male' is inside it
        if g in text:
            return g
    if "_f_" in text or "_f." in text:
        return "female"
    if "_m_" in text or "_m." in text:
        return "male"
    return "neutral"


def _as_float(arrays: dict, key: str, path: Path, ndim: int) -> np.ndarray:
    try:
        out = np.asarray(arrays[key], dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise BodyModelError(f"{path}: array '{key}' is not numeric ({exc})") from None
    if out.ndim != ndim:
        raise BodyModelError(f"{path}: array '{key}' has shape {out.shape}, expected {ndim}-d")
    if not np.isfinite(out).all():
        raise BodyModelError(f"{path}: array '{key}' holds NaN or inf")
    return out


def _parents(kintree: np.ndarray, path: Path) -> np.ndarray:
    kintree = np.asarray(kintree)
    if kintree.ndim != 2 or kintree.shape[0] != 2:
        raise BodyModelError(f"{path}: array 'kintree_table' has shape {kintree.shape}, "
                             "expected (2, K)")
    parents = kintree[0].astype(np.int64)
    parents[0] = -1  # stored as 4294967295 (uint32 -1) in the official files
    k = parents.shape[0]
    if np.any(parents[1:] < 0) or np.any(parents[1:] >= np.arange(1, k)):
        raise BodyModelError(f"{path}: 'kintree_table' parents are not topologically sorted")
    return parents


def _build(path: Path, model_type: str, gender: str, arrays: dict) -> BodyModel:
    v_template = _as_float(arrays, "v_template", path, 2)
    shapedirs = _as_float(arrays, "shapedirs", path, 3)
    posedirs = _as_float(arrays, "posedirs", path, 3)
    j_reg = _as_float(arrays, "J_regressor", path, 2)
    weights = _as_float(arrays, "weights", path, 2)
    parents = _parents(arrays["kintree_table"], path)
    v, k = v_template.shape[0], NUM_JOINTS[model_type]
    expected = {
        "v_template": (v_template.shape, (v, 3)),
        "shapedirs": (shapedirs.shape[:2], (v, 3)),
        "posedirs": (posedirs.shape, (v, 3, POSE_FEATURES[model_type])),
        "J_regressor": (j_reg.shape, (k, v)),
        "weights": (weights.shape, (v, k)),
        "kintree_table": (parents.shape, (k,)),
    }
    for key, (got, want) in expected.items():
        if tuple(got) != want:
            raise BodyModelError(f"{path}: array '{key}' has shape {tuple(got)}, expected "
                                 f"{want} for a {model_type} model")
    if (weights < 0).any():
        j, k = np.argwhere(weights < 0)[0]
        raise BodyModelError(f"{path}: array 'weights' holds {int((weights < 0).sum())} "
                             f"negative skinning weight(s), e.g. vertex {j} joint {k} = "
                             f"{weights[j, k]:.3g}; skinning weights must be >= 0")
    shapedirs, exprdirs = _split_expression(model_type, shapedirs)
    faces = np.asarray(arrays.get("f", np.zeros((0, 3))), dtype=np.int64).reshape(-1, 3)
    notice = arrays.get("notice")
    notice = str(np.asarray(notice).reshape(-1)[0]) if notice is not None and \
        np.asarray(notice).dtype.kind in "US" and np.asarray(notice).size else ""
    return BodyModel(str(path), model_type, gender, v_template, shapedirs, posedirs, j_reg,
                     weights, parents, faces, exprdirs=exprdirs, notice=notice)


def _split_expression(model_type: str, shapedirs: np.ndarray):
    """SMPL-X files pack shape and expression: 300+100 (v1.1) or 10+10 (v1.0)."""
    if model_type != "smplx":
        return shapedirs, None
    s = shapedirs.shape[2]
    if s == 400:
        return shapedirs[:, :, :300], shapedirs[:, :, 300:]
    if s == 20:
        return shapedirs[:, :, :10], shapedirs[:, :, 10:]
    return shapedirs, None


def load_dmpl(path: str | Path, num_vertices: int) -> np.ndarray:
    """DMPL blend shapes (V, 3, D) from ``dmpls/<gender>/model.npz`` (array ``eigvec``)."""
    path = Path(path)
    arrays = _read_arrays(path)
    if "eigvec" not in arrays:
        raise BodyModelError(f"{path}: DMPL file lacks array 'eigvec' "
                             f"(found {', '.join(sorted(arrays))})")
    eig = _as_float(arrays, "eigvec", path, 3)
    if eig.shape[:2] != (num_vertices, 3):
        raise BodyModelError(f"{path}: array 'eigvec' has shape {eig.shape}, expected "
                             f"({num_vertices}, 3, D) to match the body model")
    return eig


def find_model_file(folder: str | Path, model_type: str, gender: str) -> Path:
    """Locate a model file for (type, gender) under `folder` in the usual download layouts.

    Tried in order, file names compared case-insensitively: ``<type>/<gender>/model.npz``
    (AMASS), then in ``<type>/`` and in `folder` itself ``<TYPE>_<GENDER>.npz|pkl``
    (smplx naming, e.g. ``SMPLH_male.pkl`` of the MANO merge), ``<TYPE>_<GENDER>_*.npz``
    (``SMPLX_NEUTRAL_2020.npz``) and, for SMPL, ``basic[mM]odel_<g>_lbs_*.pkl``.
    """
    folder = Path(folder)
    t, g = model_type.lower(), gender.lower()
    exact = folder / t / g / "model.npz"
    if exact.is_file():
        return exact
    patterns = [rf"{t}_{g}\.(npz|pkl)", rf"{t}_{g}_.*\.(npz|pkl)"]
    if t == "smpl":
        patterns.append(rf"basicmodel_{g[0]}_lbs_.*\.pkl")
    for where in (folder / t, folder):
        files = sorted(p for p in where.iterdir() if p.is_file()) if where.is_dir() else []
        for pattern in patterns:
            for p in files:
                if re.fullmatch(pattern, p.name.lower()):
                    return p
    raise BodyModelError(
        f"{folder}: no {model_type} model for gender '{gender}'; looked for "
        f"{t}/{g}/model.npz and {t.upper()}_{g.upper()}.npz/.pkl (in {t}/ or the folder); "
        "put the downloaded model file there or fix `body_models` in the config"
    )


def find_dmpl_file(folder: str | Path, gender: str) -> Path | None:
    """``<folder>/dmpls/<gender>/model.npz`` if present, else None."""
    p = Path(folder) / "dmpls" / gender / "model.npz"
    return p if p.is_file() else None
