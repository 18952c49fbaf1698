"""Read SMPL-family ``.pkl`` model files without chumpy, scipy or arbitrary code.

Official SMPL/SMPL-H/MANO pickles (Python 2, latin-1) hold ``chumpy.ch.Ch`` objects and
``scipy.sparse.csc_matrix`` regressors. chumpy does not import on NumPy >= 1.24 and
unpickling runs whatever callable a file names, so we use a restricted unpickler that
admits only the handful of classes these files need and maps them to inert stand-ins.
"""

from __future__ import annotations

import functools
import math
import os
import pickle
import struct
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


class _ArrayClass:
    """Stands for ``numpy.ndarray`` inside a pickle: model pickles only pass the class to
    ``_reconstruct``; calling it directly would allocate any shape the file declares."""

    def __call__(self, *args: Any) -> Any:
        raise pickle.UnpicklingError("the pickle calls numpy.ndarray directly, which model "
                                     "files never do")


_NDARRAY = _ArrayClass()


def _numpy_reconstruct(max_bytes: int | None, subtype: Any, shape: Any, dtype: Any) -> Any:
    """numpy's ``_reconstruct`` for plain ndarrays whose declared size fits `max_bytes` (a
    model file writes shape (0,) here and the data in the state that follows)."""
    if subtype is not _NDARRAY and subtype is not np.ndarray:
        raise pickle.UnpicklingError(f"refusing to reconstruct an array of class {subtype!r}")
    _check_size(shape, np.dtype(dtype).itemsize, max_bytes)
    return _multiarray()._reconstruct(np.ndarray, shape, dtype)


def _check_size(shape: Any, itemsize: int, max_bytes: int | None) -> None:
    if not isinstance(shape, tuple) or not all(isinstance(n, int) and n >= 0 for n in shape):
        raise pickle.UnpicklingError(f"an array declares the shape {shape!r}, not a tuple of "
                                     "sizes")
    size = itemsize * math.prod(shape)
    if max_bytes is not None and size > max_bytes:
        raise pickle.UnpicklingError(f"an array declares the shape {shape} ({size:,} bytes), "
                                     f"more than the whole file holds ({max_bytes:,} bytes)")


def _numpy_scalar(*args: Any) -> Any:
    return _multiarray().scalar(*args)


def _multiarray() -> Any:
    """numpy's C module of array constructors: ``numpy._core.multiarray`` from numpy 2,
    ``numpy.core.multiarray`` before (numpy 1.26 has an empty ``numpy._core`` stub package,
    so its presence alone says nothing)."""
    core = getattr(np, "_core", None)
    return getattr(core, "multiarray", None) or np.core.multiarray  # type: ignore[attr-defined]


def _latin1_encode(text: str, encoding: str = "latin1") -> bytes:
    # Python 3 writes bytes into protocol 0-2 pickles as _codecs.encode(text, 'latin1')
    if encoding.lower().replace("-", "") not in ("latin1", "iso88591"):
        raise pickle.UnpicklingError(f"refusing _codecs.encode with encoding {encoding!r}")
    return text.encode("latin1")


_ALLOWED: dict[tuple[str, str], Any] = {
    ("_codecs", "encode"): _latin1_encode,
    ("numpy.core.multiarray", "scalar"): _numpy_scalar,
    ("numpy._core.multiarray", "scalar"): _numpy_scalar,
    ("numpy", "ndarray"): _NDARRAY,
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


_RECONSTRUCT = {("numpy.core.multiarray", "_reconstruct"),
                ("numpy._core.multiarray", "_reconstruct")}
#: the most values a sparse matrix may expand to (SMPL-X's regressors: 55 x 10,475 = 0.6 M)
MAX_DENSE_VALUES = 1 << 25
#: how deeply chumpy objects may wrap one another before the value (real files: 1 or 2)
_MAX_NESTING = 8


class _RestrictedUnpickler(pickle.Unpickler):
    def __init__(self, fileobj: Any, encoding: str, max_array_bytes: int | None) -> None:
        super().__init__(fileobj, encoding=encoding)
        self.max_array_bytes = max_array_bytes

    def find_class(self, module: str, name: str) -> Any:
        if module.startswith("chumpy"):
            return _ChumpyStub
        if (module, name) in _RECONSTRUCT:
            return functools.partial(_numpy_reconstruct, self.max_array_bytes)
        try:
            return _ALLOWED[(module, name)]
        except KeyError:
            raise pickle.UnpicklingError(
                f"forbidden object {module}.{name} in pickle; only numpy arrays, "
                "chumpy arrays and scipy sparse matrices are allowed"
            ) from None


def load_restricted(fileobj: Any, encoding: str = "latin1",
                    max_array_bytes: int | None = None) -> Any:
    """Unpickle numpy arrays, dicts, lists and plain values only (no other callable can
    run). max_array_bytes: refuse arrays declared larger than this (e.g. the file's size).

    Raises pickle.UnpicklingError with a one-line reason for anything else, including
    pickles that declare objects too large for memory, nest too deeply or are cut short."""
    try:
        return _RestrictedUnpickler(fileobj, encoding, max_array_bytes).load()
    except pickle.UnpicklingError:
        raise
    except MemoryError:
        raise pickle.UnpicklingError("the pickle declares an object too large for memory "
                                     "(a length or shape no model file has)") from None
    except RecursionError:
        raise pickle.UnpicklingError("the pickle nests objects too deeply") from None
    except EOFError:
        raise pickle.UnpicklingError("the pickle is empty or cut short (no STOP opcode)") \
            from None
    except (ValueError, TypeError, AttributeError, IndexError, KeyError, OverflowError,
            struct.error) as exc:  # bad opcodes, arguments or protocol
        raise pickle.UnpicklingError(f"not a readable pickle ({_first_line(exc)})") from None


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0].rstrip(".") if text else type(exc).__name__


def load_model_pickle(path: str | Path) -> dict[str, Any]:
    """Read a SMPL-family pickle safely.

    Returns a dict of the file's entries with chumpy arrays and sparse matrices turned
    into dense NumPy arrays. Raises BodyModelError (one line: the file, the reason, the
    fix) for forbidden objects, damaged or hostile files and entries that are not arrays.
    """
    path = Path(path)
    fix = "download the model file again, or convert it to .npz with its owner's tools"
    try:
        with open(path, "rb") as fh:
            raw = load_restricted(fh, max_array_bytes=os.fstat(fh.fileno()).st_size)
    except pickle.UnpicklingError as exc:
        raise BodyModelError(f"{path}: {_first_line(exc)}; {fix}") from None
    except OSError as exc:
        raise BodyModelError(f"{path}: cannot read the file ({exc.strerror})") from None
    if not isinstance(raw, dict):
        raise BodyModelError(f"{path}: expected a dict of arrays, found "
                             f"{type(raw).__name__}; {fix}")
    out = {}
    for k, v in raw.items():
        if isinstance(k, bytes):
            k = k.decode("latin1")
        if not isinstance(k, str):
            raise BodyModelError(f"{path}: a key of type {type(k).__name__}; a model pickle "
                                 f"maps names to arrays; {fix}")
        out[k] = _to_array(v, k, path)
    return out


def _to_array(value: Any, key: str, path: Path, depth: int = 0) -> Any:
    """Turn chumpy/sparse stand-ins into dense NumPy arrays; leave other values alone."""
    if isinstance(value, _ChumpyStub):
        if depth >= _MAX_NESTING:
            raise BodyModelError(f"{path}: array '{key}' is a chumpy object wrapped more than "
                                 f"{_MAX_NESTING} deep (a loop?); the file is damaged")
        state = value.state if isinstance(value.state, dict) else {}
        for field in ("x", "a", "r"):  # Ch keeps its value in 'x'; wrappers in 'a'
            if field in state:
                return _to_array(state[field], key, path, depth + 1)
        raise BodyModelError(
            f"{path}: array '{key}' is a chumpy object without a stored value "
            f"(fields {sorted(map(str, state))}); convert the file to .npz with its owner's "
            "tools"
        )
    if isinstance(value, _SparseStub):
        return _sparse_to_dense(value, key, path)
    return value


def _sparse_to_dense(value: _SparseStub, key: str, path: Path) -> np.ndarray:
    """The dense (rows, cols) float64 matrix of a csc / csr stand-in (checked first: a
    damaged file must not index out of range or allocate without bound)."""
    rows, cols, data, shape = sparse_triplets(value, key, path, MAX_DENSE_VALUES)
    dense = np.zeros(shape, dtype=np.float64)
    dense[rows, cols] = data
    return dense


def sparse_triplets(value: Any, key: str, path: Path, max_values: int | None = None
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, tuple[int, int]]:
    """(rows, cols, data, shape) of an unpickled scipy csc / csr matrix (as
    ``load_restricted`` returns it), never densified; its arrays are checked to describe
    one. max_values: refuse shapes of more cells (None: any shape). Raises BodyModelError
    naming the file and the key."""
    if not isinstance(value, _SparseStub):
        raise BodyModelError(f"{path}: key '{key}' is not a scipy csc/csr sparse matrix")
    state = value.state
    if isinstance(state, tuple) and len(state) == 2:  # (dict, slotstate)
        state = state[0]
    try:
        data = np.asarray(state["data"], dtype=np.float64).ravel()
        indices = np.asarray(state["indices"], dtype=np.int64).ravel()
        indptr = np.asarray(state["indptr"], dtype=np.int64).ravel()
        shape = tuple(int(s) for s in state.get("_shape", state.get("shape")))
    except (KeyError, TypeError, ValueError, AttributeError, OverflowError) as exc:
        raise BodyModelError(f"{path}: sparse array '{key}' lacks {_first_line(exc)}") \
            from None
    problem = _sparse_problem(value.kind, data, indices, indptr, shape, max_values)
    if problem:
        raise BodyModelError(f"{path}: sparse array '{key}' is damaged: {problem}")
    major = np.repeat(np.arange(len(indptr) - 1), np.diff(indptr))
    rows, cols = (indices, major) if value.kind == "csc" else (major, indices)  # csc: by column
    return rows, cols, data, (shape[0], shape[1])


def _sparse_problem(kind: str, data: np.ndarray, indices: np.ndarray, indptr: np.ndarray,
                    shape: tuple[int, ...], max_values: int | None) -> str | None:
    """What is wrong with a compressed sparse matrix's arrays, or None."""
    if len(shape) != 2 or min(shape) < 0:
        return f"shape {shape} is not (rows, cols)"
    if max_values is not None and shape[0] * shape[1] > max_values:
        return f"shape {shape} is larger than any model matrix ({max_values:,} values)"
    major, minor = (shape[1], shape[0]) if kind == "csc" else shape
    if len(indptr) != major + 1 or indptr[0] != 0 or np.any(np.diff(indptr) < 0):
        return f"indptr is not {major + 1} rising offsets from 0"
    if indptr[-1] != len(indices) or len(indices) != len(data):
        return (f"indptr ends at {indptr[-1]} with {len(indices)} indices and "
                f"{len(data)} values")
    if len(indices) and (indices.min() < 0 or indices.max() >= minor):
        return f"an index lies outside 0..{minor - 1}"
    return None
