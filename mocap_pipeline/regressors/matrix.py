"""Regressor matrix files: dense ``.npy`` / ``.npz``, scipy-style sparse ``.npz``."""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np

from ..errors import ConfigError
from ..files import write_npz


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
    """Write a (J, V) matrix as ``.npz``, atomically and with the same bytes each time.

    sparse=False: one dense array ``weights``; True: scipy's coo layout (``row``, ``col``,
    ``data``, ``shape``, ``format``), readable by ``scipy.sparse.load_npz`` too."""
    w = np.asarray(weights, dtype=np.float64)
    if sparse:
        rows, cols = np.nonzero(w)
        arrays = {"row": rows.astype(np.int32), "col": cols.astype(np.int32),
                  "data": w[rows, cols], "shape": np.array(w.shape, dtype=np.int64),
                  "format": np.array(b"coo")}
    else:
        arrays = {"weights": w}
    return write_npz(path, arrays, compress=True)
