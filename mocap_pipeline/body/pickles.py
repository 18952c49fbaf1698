"""Read SMPL-family ``.pkl`` model files without chumpy, scipy or arbitrary code.

Official SMPL/SMPL-H/MANO pickles (Python 2, latin-1) hold ``chumpy.ch.Ch`` objects and
``scipy.sparse.csc_matrix`` regressors. chumpy does not import on NumPy >= 1.24 and
unpickling runs whatever callable a file names, so we use a restricted unpickler that
admits only the handful of classes these files need and maps them to inert stand-ins.
"""

from __future__ import annotations

import pickle
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import BodyModelError


# Stand-in for any chumpy object: the pickle restores its __dict__ via __setstate__.
class _ChumpyStub:
    def __setstate__(self, state: Any) -> None:
        self.state = state

    def __reduce__(self):  # never re-pickle a stand-in
        raise TypeError("chumpy stand-ins cannot be pickled")


class _SparseStub:
    """Stand-in for scipy.sparse.{csc,csr}_matrix; keeps the arrays that define it.

    Unpickling creates it with __new__ (no __init__), so its kind is a class attribute.
    """

    kind = "csc"
    state: Any = None

    def __setstate__(self, state: Any) -> None:
        self.state = state


class _CscStub(_SparseStub):
    kind = "csc"


class _CsrStub(_SparseStub):
    kind = "csr"


def _numpy_reconstruct(*args: Any) -> Any:
    return np._core.multiarray._reconstruct(*args) if hasattr(np, "_core") else \
        np.core.multiarray._reconstruct(*args)  # type: ignore[attr-defined]


def _numpy_scalar(*args: Any) -> Any:
    mod = np._core.multiarray if hasattr(np, "_core") else np.core.multiarray  # type: ignore
    return mod.scalar(*args)


def _latin1_encode(text: str, encoding: str = "latin1") -> bytes:
    # Python 3 writes bytes into protocol 0-2 pickles as _codecs.encode(text, 'latin1')
    if encoding.lower().replace("-", "") not in ("latin1", "iso88591"):
        raise pickle.UnpicklingError(f"refusing _codecs.encode with encoding {encoding!r}")
    return text.encode("latin1")


_ALLOWED: dict[tuple[str, str], Any] = {
    ("_codecs", "encode"): _latin1_encode,
    ("numpy.core.multiarray", "_reconstruct"): _numpy_reconstruct,
    ("numpy._core.multiarray", "_reconstruct"): _numpy_reconstruct,
    ("numpy.core.multiarray", "scalar"): _numpy_scalar,
    ("numpy._core.multiarray", "scalar"): _numpy_scalar,
    ("numpy", "ndarray"): np.ndarray,
    ("numpy", "dtype"): np.dtype,
    ("scipy.sparse.csc", "csc_matrix"): _CscStub,
    ("scipy.sparse._csc", "csc_matrix"): _CscStub,
    ("scipy.sparse.csr", "csr_matrix"): _CsrStub,
    ("scipy.sparse._csr", "csr_matrix"): _CsrStub,
    ("copy_reg", "_reconstructor"): None,  # filled below: object.__new__ for stubs only
    ("copyreg", "_reconstructor"): None,
    ("__builtin__", "object"): object,
    ("builtins", "object"): object,
}


def _reconstructor(cls: type, base: type, state: Any) -> Any:
    # copy_reg._reconstructor(cls, object, None) is how Python 2 pickles plain objects.
    if not (isinstance(cls, type) and issubclass(cls, (_ChumpyStub, _SparseStub))):
        raise pickle.UnpicklingError(f"refusing to construct {cls!r}")
    return object.__new__(cls)


_ALLOWED[("copy_reg", "_reconstructor")] = _reconstructor
_ALLOWED[("copyreg", "_reconstructor")] = _reconstructor


class _RestrictedUnpickler(pickle.Unpickler):
    def find_class(self, module: str, name: str) -> Any:
        if module.startswith("chumpy"):
            return _ChumpyStub
        try:
            return _ALLOWED[(module, name)]
        except KeyError:
            raise pickle.UnpicklingError(
                f"forbidden object {module}.{name} in pickle; only numpy arrays, "
                "chumpy arrays and scipy sparse matrices are allowed"
            ) from None


def _to_array(value: Any, key: str, path: Path) -> Any:
    """Turn chumpy/sparse stand-ins into dense NumPy arrays; leave other values alone."""
    if isinstance(value, _ChumpyStub):
        state = value.state if isinstance(value.state, dict) else {}
        for field in ("x", "a", "r"):  # Ch keeps its value in 'x'; wrappers in 'a'
            if field in state:
                return _to_array(state[field], key, path)
        raise BodyModelError(
            f"{path}: array '{key}' is a chumpy object without a stored value "
            f"(fields {sorted(state)}); convert the file to .npz with its owner's tools"
        )
    if isinstance(value, _SparseStub):
        return _sparse_to_dense(value, key, path)
    return value


def _sparse_to_dense(value: _SparseStub, key: str, path: Path) -> np.ndarray:
    state = value.state
    if isinstance(state, tuple) and len(state) == 2:  # (dict, slotstate)
        state = state[0]
    try:
        data = np.asarray(state["data"], dtype=np.float64)
        indices = np.asarray(state["indices"], dtype=np.int64)
        indptr = np.asarray(state["indptr"], dtype=np.int64)
        shape = tuple(int(s) for s in state.get("_shape", state.get("shape")))
    except (KeyError, TypeError) as exc:
        raise BodyModelError(f"{path}: sparse array '{key}' lacks {exc}") from None
    dense = np.zeros(shape, dtype=np.float64)
    major = np.repeat(np.arange(len(indptr) - 1), np.diff(indptr))
    if value.kind == "csc":  # indptr runs over columns
        dense[indices, major] = data
    else:
        dense[major, indices] = data
    return dense


def load_restricted(fileobj: Any, encoding: str = "latin1") -> Any:
    """Unpickle numpy arrays, dicts, lists and plain values only (no other callable can
    run); raises pickle.UnpicklingError for anything else."""
    return _RestrictedUnpickler(fileobj, encoding=encoding).load()


def load_model_pickle(path: str | Path) -> dict[str, Any]:
    """Read a SMPL-family pickle safely.

    Returns a dict of the file's entries with chumpy arrays and sparse matrices turned
    into dense NumPy arrays. Raises BodyModelError for forbidden objects or bad files.
    """
    path = Path(path)
    try:
        with open(path, "rb") as fh:
            raw = _RestrictedUnpickler(fh, encoding="latin1").load()
    except pickle.UnpicklingError as exc:
        raise BodyModelError(f"{path}: {exc}") from None
    except (EOFError, ValueError, TypeError, AttributeError, IndexError) as exc:
        raise BodyModelError(f"{path}: not a readable model pickle ({exc})") from None
    if not isinstance(raw, dict):
        raise BodyModelError(f"{path}: expected a dict of arrays, found {type(raw).__name__}")
    return {str(k): _to_array(v, str(k), path) for k, v in raw.items()}
