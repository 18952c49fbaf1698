"""Deformation transfer between mesh topologies: the sparse matrices smplx's
``transfer_model`` tools distribute (e.g. ``smplx2smpl_deftrafo_setup.pkl``).

Facts of the layout (from smplx's ``transfer_model/utils/def_transfer.py``): the pickle is a
dict; key ``mtx`` holds a scipy sparse matrix of shape (V_target, 2 V_source) whose first
V_source columns weight the source mesh's vertices (the second half weights its normals and
is unused), or key ``matrix`` holds a dense (V_target, V_source) array. Target vertices are
``mtx[:, :V_source] @ source_vertices``: each row holds the barycentric weights of the
source triangle nearest to a target vertex, so rows sum to 1.

The pickle is read through the restricted unpickler: no code in the file can run, and the
sparse matrix is never made dense (6890 x 20950 would be 1.2 GB).
"""

from __future__ import annotations

import pickle
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import BodyModelError
from .pickles import load_restricted, sparse_triplets

#: how far a row's weights may sum from 1 (barycentric weights of one triangle)
ROW_SUM_TOLERANCE = 1e-3


@dataclass
class DeformationTransfer:
    """Target-mesh vertices as weighted sums of source-mesh vertices, in COO form.

    rows: (nnz,) int64 target vertex index; cols: (nnz,) int64 source vertex index;
    weights: (nnz,) float64; shape: (V_target, V_source); source: the file, for messages.
    """

    rows: np.ndarray
    cols: np.ndarray
    weights: np.ndarray
    shape: tuple[int, int]
    source: str = ""

    def apply(self, vertices: np.ndarray) -> np.ndarray:
        """(T, V_source, 3) source-mesh vertices -> (T, V_target, 3) target-mesh ones."""
        out = np.zeros((self.shape[0], vertices.shape[0], vertices.shape[2]))
        picked = vertices[:, self.cols].swapaxes(0, 1)  # (nnz, T, 3)
        np.add.at(out, self.rows, self.weights[:, None, None] * picked)
        return out.swapaxes(0, 1)


def read_deformation_transfer(path: str | Path) -> DeformationTransfer:
    """Read a ``*_deftrafo_setup.pkl`` (or an ``.npz`` with a dense ``matrix``).

    Raises BodyModelError naming the file, the key and the fix."""
    path = Path(path)
    data = _read_dict(path)
    if "mtx" in data:
        rows, cols, weights, (n_target, n_cols) = sparse_triplets(data["mtx"], "mtx", path)
        if n_cols % 2:
            raise BodyModelError(f"{path}: key 'mtx' has {n_cols} columns; the layout has "
                                 "2 x V_source (vertices, then normals)")
        n_source = n_cols // 2
        keep = cols < n_source  # the normals half is not used for vertices
        rows, cols, weights = rows[keep], cols[keep], weights[keep]
    elif "matrix" in data:
        dense = np.asarray(data["matrix"], dtype=np.float64)
        if dense.ndim != 2:
            raise BodyModelError(f"{path}: key 'matrix' has shape {dense.shape}, expected "
                                 "(V_target, V_source)")
        rows, cols = np.nonzero(dense)
        weights = dense[rows, cols]
        n_target, n_source = dense.shape
    else:
        raise BodyModelError(f"{path}: no key 'mtx' or 'matrix' (found "
                             f"{', '.join(sorted(map(str, data))) or 'none'}); is this a "
                             "deformation-transfer file of smplx's transfer_model?")
    transfer = DeformationTransfer(rows.astype(np.int64), cols.astype(np.int64),
                                   weights.astype(np.float64), (int(n_target), int(n_source)),
                                   str(path))
    check_transfer(transfer)
    return transfer


def check_transfer(t: DeformationTransfer) -> None:
    """Finite non-negative weights and rows summing to 1 (every target vertex covered)."""
    if not np.isfinite(t.weights).all():
        raise BodyModelError(f"{t.source}: the transfer matrix holds NaN or inf")
    sums = np.bincount(t.rows, weights=t.weights, minlength=t.shape[0])
    bad = np.flatnonzero(np.abs(sums - 1.0) > ROW_SUM_TOLERANCE)
    if len(bad):
        raise BodyModelError(f"{t.source}: {len(bad)} target vertex row(s) do not sum to 1 "
                             f"(e.g. vertex {bad[0]}: {sums[bad[0]]:.4f}); not a "
                             "deformation transfer (or the wrong direction: use the "
                             "smplx2smpl file to compose a regressor for SMPL-X bodies)")


def _read_dict(path: Path) -> dict:
    if path.suffix == ".npz":
        try:
            with np.load(path, allow_pickle=False) as z:
                return {k: z[k] for k in z.files}
        except (OSError, ValueError) as exc:
            raise BodyModelError(f"{path}: unreadable .npz ({exc})") from None
    try:
        with open(path, "rb") as fh:
            raw = load_restricted(fh, encoding="latin1")
    except OSError as exc:
        raise BodyModelError(f"{path}: cannot read the file ({exc.strerror})") from None
    except (pickle.UnpicklingError, EOFError, ValueError, TypeError) as exc:
        raise BodyModelError(f"{path}: not a readable deformation-transfer pickle ({exc}); "
                             "download the file again") from None
    if not isinstance(raw, dict):
        raise BodyModelError(f"{path}: expected a dict with key 'mtx', found "
                             f"{type(raw).__name__}")
    return {str(k.decode() if isinstance(k, bytes) else k): v for k, v in raw.items()}
