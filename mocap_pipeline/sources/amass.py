"""Read AMASS archives: ``<ROOT>/<SUBSET>/<SUBJECT>/<SEQUENCE>.npz`` into Motion records.

Both releases are understood:
- SMPL+H G (``*_poses.npz``): ``poses`` (T, 156), ``trans``, ``betas`` (16,), ``dmpls`` (T, 8)
  (absent in some subsets), ``mocap_framerate``, ``gender`` (text or bytes).
- SMPL-X N/G (``*_stageii.npz``): ``poses`` (T, 165) or the split keys ``root_orient``,
  ``pose_body``, ``pose_jaw``, ``pose_eye``, ``pose_hand``; ``mocap_frame_rate``;
  ``surface_model_type``.
Shape-only files (``shape.npz``, ``*_stagei.npz``) are not motions and are skipped. Files
are opened with ``allow_pickle=False``: nothing in an input can run code.

An input is opened once (``open_input``): hashed, checked and read through that one
descriptor, so its recorded size and sha256 are those of the bytes converted; one that
vanishes, changes or stops being a regular file during the run is a skipped input
(``MID_RUN``), never a hang or a traceback.
"""

from __future__ import annotations

import contextlib
import errno
import os
import stat
import zipfile
import zlib
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import BinaryIO

import numpy as np

from ..errors import BadInput, input_reason
from ..files import NotRegularFile, file_kind, open_regular, sha256_stream
from ..records import Motion, Skipped
from ..skeleton import NUM_JOINTS
from .splits import SKIP, assign_split, skip_reason

#: pose width -> model type
_WIDTH_TO_TYPE = {3 * k: t for t, k in NUM_JOINTS.items()}
_FPS_KEYS = ("mocap_framerate", "mocap_frame_rate")
#: SMPL-X split keys in packing order, with their widths
_SPLIT_KEYS = (("root_orient", 3), ("pose_body", 63), ("pose_jaw", 3), ("pose_eye", 6),
               ("pose_hand", 90))
MIN_FPS, MAX_FPS = 10.0, 1000.0
#: the only keys read; marker data (often the largest arrays in a file) is never loaded
MOTION_KEYS = frozenset({"poses", "trans", "betas", "dmpls", "gender", "surface_model_type",
                         "expression", "v_template", *_FPS_KEYS, *(k for k, _ in _SPLIT_KEYS)})
#: arrays with a frame axis first, and arrays that must hold real floating-point numbers
_FRAME_KEYS = frozenset({"poses", "trans", "dmpls", "expression", *(k for k, _ in _SPLIT_KEYS)})
_REAL_KEYS = _FRAME_KEYS | {"betas", "v_template"}


@dataclass(frozen=True)
class ReadLimits:
    """What the reader accepts, checked from the zip directory and the ``.npy`` headers
    before any array is decompressed (a 3 MB file may inflate to gigabytes).

    max_frames: frames per array (1,000,000 is 2.3 h at 120 Hz); max_array_bytes: bytes of
    one decompressed array; max_translation_m: how far ``trans`` may reach from the origin.
    """

    max_frames: int = 1_000_000
    max_array_bytes: int = 1 << 30
    max_translation_m: float = 1000.0


_GENDERS = {"male": "male", "female": "female", "neutral": "neutral",
            "m": "male", "f": "female", "n": "neutral"}


class NotAMotion(BadInput):
    """A valid AMASS file that holds no motion (shape-only ``shape.npz``, ``*_stagei.npz``)."""


def is_shape_only_name(name: str) -> bool:
    return name == "shape.npz" or name.endswith("_stagei.npz")


def read_motion(path: str | Path, root: str | Path | None = None,
                split: str = "train", limits: ReadLimits = ReadLimits(), *,
                stream: BinaryIO | None = None) -> Motion:
    """Read one AMASS sequence file.

    path: the ``.npz`` file; root: archive root used for the ids and ``relpath`` (default:
    three levels up, i.e. ``<ROOT>/<SUBSET>/<SUBJECT>/<file>``).
    Raises BadInput (one line naming the file, the key and the fix) for unusable files and
    NotAMotion for shape-only files. limits: sizes and ranges refused before reading.
    stream: the file already open (``open_input``), read instead of opening `path`.
    """
    path = Path(path)
    relpath = _relpath(path, root)
    if is_shape_only_name(path.name):
        raise NotAMotion(f"{relpath}: shape-only file (betas, no poses); not a motion")
    if stream is None:
        with _opened(path, relpath) as own:
            data = _load_npz(own, relpath, limits)
    else:
        data = _load_npz(stream, relpath, limits)
    if "poses" not in data and "root_orient" not in data:
        if "betas" in data:
            raise NotAMotion(f"{relpath}: holds betas but no poses; not a motion")
        raise BadInput(f"{relpath}: no 'poses' key (motion keys found: "
                       f"{', '.join(sorted(data)) or 'none'}); expected an AMASS *_poses.npz "
                       "or *_stageii.npz file")
    poses = _poses(data, relpath)
    model_type = _model_type(data, poses, relpath)
    t = poses.shape[0]
    trans = _array(data, "trans", relpath, (t, 3))
    reach = float(np.abs(trans).max())
    if reach > limits.max_translation_m:
        raise BadInput(f"{relpath}: key 'trans' reaches {reach:.3g} m from the origin, beyond "
                       f"max_translation_m = {limits.max_translation_m:g} m (float32 joints "
                       "lose millimetres there); not a plausible capture")
    betas = _betas(data, relpath)
    dmpls = _array(data, "dmpls", relpath, (t, None)) if "dmpls" in data else None
    expression = _array(data, "expression", relpath, (t, None)) if "expression" in data else None
    if expression is not None and not np.any(expression):
        expression = None
    v_template = _array(data, "v_template", relpath, (None, 3)) if "v_template" in data \
        else None
    parts = PurePosixPath(relpath).parts
    return Motion(
        poses=poses, trans=trans, betas=betas, dmpls=dmpls,
        gender=_gender(data, relpath), fps=_fps(data, relpath), model_type=model_type,
        subset=parts[0] if len(parts) > 1 else "",
        subject=parts[1] if len(parts) > 2 else "",
        sequence=sequence_name(path.name), relpath=relpath, split=split,
        expression=expression, v_template=v_template,
    )


def sequence_name(filename: str) -> str:
    """File name without ``.npz`` and the release suffix (``_poses``, ``_stageii``)."""
    stem = filename[:-4] if filename.endswith(".npz") else filename
    for suffix in ("_poses", "_stageii"):
        if stem.endswith(suffix):
            return stem[: -len(suffix)]
    return stem


def _relpath(path: Path, root: str | Path | None) -> str:
    """Path relative to the archive root, taken lexically: files may be symlinks (git-annex,
    DataLad, DVC stores) and must keep their archive path, not their target's."""
    if root is None:
        return "/".join(path.parts[-3:])
    rel = os.path.relpath(os.path.abspath(path), os.path.abspath(root))
    return Path(rel).as_posix() if not rel.startswith("..") else path.as_posix()


@contextlib.contextmanager
def _opened(path: Path, relpath: str) -> Iterator[BinaryIO]:
    """`path` open for reading (``files.open_regular``); BadInput when it cannot be."""
    try:
        stream = open_regular(path)
    except NotRegularFile as exc:
        raise BadInput(f"{relpath}: {not_regular(exc.kind)}") from None
    except OSError as exc:
        raise BadInput(f"{relpath}: cannot open the file ({exc.strerror})") from None
    with stream:
        yield stream


def not_regular(kind: str) -> str:
    """The reason of an entry that is not a regular file (`kind`: ``files.file_kind``)."""
    return f"not a regular file ({kind}); only regular .npz files are read"


def _load_npz(stream: BinaryIO, relpath: str, limits: ReadLimits) -> dict[str, np.ndarray]:
    """The motion keys' arrays of the open npz `stream`, after its directory and headers
    pass `limits` (every read starts from the stream's beginning)."""
    stream.seek(0)
    magic = stream.read(4)
    if magic != b"PK\x03\x04":  # np.load would try to unpickle anything that is not a zip
        what = "empty file" if not magic else "not a zip archive"
        raise BadInput(f"{relpath}: not a readable .npz file ({what}); "
                       "re-download or re-extract it")
    try:
        stream.seek(0)
        _check_headers(stream, relpath, limits)
    except (zipfile.BadZipFile, OSError, EOFError, ValueError, zlib.error) as exc:
        raise BadInput(f"{relpath}: unreadable .npz directory or array header ({exc}); "
                       "re-download or re-extract it") from None
    try:
        stream.seek(0)
        with np.load(stream, allow_pickle=False) as npz:
            if not isinstance(npz, np.lib.npyio.NpzFile):
                raise BadInput(f"{relpath}: a bare .npy array, not an .npz archive of keys")
            return {k: npz[k] for k in npz.files if k in MOTION_KEYS}
    except BadInput:
        raise
    except zipfile.BadZipFile as exc:
        raise BadInput(f"{relpath}: not a readable .npz (zip) file ({exc}); "
                       "re-download or re-extract it") from None
    except ValueError as exc:
        if "allow_pickle" in str(exc):
            raise BadInput(f"{relpath}: holds pickled Python objects, refused for safety; "
                           "re-save its arrays with numpy.savez") from None
        raise BadInput(f"{relpath}: corrupt array data ({exc}); re-download it") from None
    except (OSError, EOFError, zlib.error) as exc:
        raise BadInput(f"{relpath}: truncated or unreadable file ({exc}); "
                       "re-download or re-extract it") from None


def member_key(name: str) -> str:
    """The key np.load gives a zip member: its name without ``.npy`` (any other name as it
    is: np.load reads a member named ``poses`` as the key ``poses`` too)."""
    return name[:-4] if name.endswith(".npy") else name


def _member_header(zf: zipfile.ZipFile, info: zipfile.ZipInfo) -> tuple[tuple, np.dtype]:
    """(shape, dtype) from the .npy header of one zip member (ValueError if it has none)."""
    with zf.open(info) as fh:
        version = np.lib.format.read_magic(fh)
        read = np.lib.format.read_array_header_1_0 if version == (1, 0) else \
            np.lib.format.read_array_header_2_0
        shape, _, dtype = read(fh)
    return shape, dtype


def _check_headers(stream: BinaryIO, relpath: str, limits: ReadLimits) -> None:
    """Refuse, from the zip directory and the .npy headers alone, arrays too large to
    decompress, too many frames, and pose-like arrays that are not real floats: every
    member np.load would read as a motion key, whatever its name (``member_key``)."""
    with zipfile.ZipFile(stream) as zf:
        members: dict[str, str] = {}
        for info in zf.infolist():
            key = member_key(info.filename)
            if key not in MOTION_KEYS:
                continue
            if key in members:  # which one np.load reads depends on its version
                raise BadInput(f"{relpath}: key '{key}' is stored twice (members "
                               f"{members[key]!r} and {info.filename!r}); re-save the file "
                               "with numpy.savez")
            members[key] = info.filename
            if info.file_size > limits.max_array_bytes:
                raise BadInput(f"{relpath}: array '{key}' is {info.file_size / 2**20:,.0f} MiB "
                               f"decompressed, more than {limits.max_array_bytes / 2**20:,.0f} "
                               "MiB (max_array_mb); refused before reading it")
            shape, dtype = _member_header(zf, info)
            if key in _FRAME_KEYS and shape and shape[0] > limits.max_frames:
                raise BadInput(f"{relpath}: key '{key}' declares {shape[0]:,} frames, more "
                               f"than max_frames = {limits.max_frames:,}; refused before "
                               "reading it")
            if key in _REAL_KEYS and dtype.kind not in "fO":  # O: refused as pickled later
                what = "is not numeric" if dtype.kind in "USV" else "is not real floats"
                raise BadInput(f"{relpath}: key '{key}' {what} (dtype {dtype}); expected "
                               "real floating-point numbers (not text, integers or complex)")
            _check_declared_bytes(relpath, key, shape, dtype, info.file_size)


def _check_declared_bytes(relpath: str, key: str, shape: tuple, dtype: np.dtype,
                          member_bytes: int) -> None:
    """Refuse a header that declares more data than its member holds: np.load allocates
    the declared array before it finds the data missing."""
    if dtype.kind == "O":  # pickled: refused when read
        return
    declared = int(np.prod(shape, dtype=object)) * dtype.itemsize
    if declared > member_bytes:
        raise BadInput(f"{relpath}: key '{key}' declares {declared:,} bytes of data (shape "
                       f"{shape}) but its member holds {member_bytes:,} bytes; the file is "
                       "cut short or forged: re-download or re-extract it")


def _array(data: Mapping, key: str, relpath: str, shape: tuple) -> np.ndarray:
    """A finite float64 array of `shape` (None = any size) from `data[key]`."""
    if key not in data:
        raise BadInput(f"{relpath}: missing key '{key}'")
    try:
        arr = np.asarray(data[key], dtype=np.float64)
    except (TypeError, ValueError):
        raise BadInput(f"{relpath}: key '{key}' is not numeric "
                       f"(dtype {data[key].dtype})") from None
    fits = arr.ndim == len(shape) and all(
        w is None or s == w for s, w in zip(arr.shape, shape, strict=True))
    if not fits:
        want = "(" + ", ".join("*" if w is None else str(w) for w in shape) + ")"
        raise BadInput(f"{relpath}: key '{key}' has shape {arr.shape}, expected {want}")
    if not np.isfinite(arr).all():
        bad = int(np.size(arr) - np.isfinite(arr).sum())
        raise BadInput(f"{relpath}: key '{key}' holds {bad} NaN/inf values")
    return arr


def _poses(data: Mapping, relpath: str) -> np.ndarray:
    if "poses" in data:
        poses = np.asarray(data["poses"])
        if poses.ndim != 2:
            raise BadInput(f"{relpath}: key 'poses' has shape {poses.shape}, expected (T, 156) "
                           "or (T, 165)")
        if poses.shape[0] == 0:
            raise BadInput(f"{relpath}: key 'poses' has zero frames")
        if poses.shape[1] not in _WIDTH_TO_TYPE:
            raise BadInput(f"{relpath}: key 'poses' has {poses.shape[1]} values per frame; "
                           "expected 72 (SMPL), 156 (SMPL+H) or 165 (SMPL-X)")
        return _array(data, "poses", relpath, (poses.shape[0], poses.shape[1]))
    t = np.shape(data["root_orient"])[0] if np.ndim(data["root_orient"]) == 2 else -1
    if t == 0:
        raise BadInput(f"{relpath}: key 'root_orient' has zero frames")
    parts = [_array(data, k, relpath, (t, w)) for k, w in _SPLIT_KEYS]
    return np.concatenate(parts, axis=1)


def _model_type(data: Mapping, poses: np.ndarray, relpath: str) -> str:
    by_width = _WIDTH_TO_TYPE[poses.shape[1]]
    if "surface_model_type" in data:
        declared = _text(data["surface_model_type"]).lower().replace("+", "")
        declared = {"smplhg": "smplh", "smplh": "smplh"}.get(declared, declared)
        if declared in NUM_JOINTS and declared != by_width:
            raise BadInput(f"{relpath}: 'surface_model_type' says {declared} but 'poses' has "
                           f"{poses.shape[1]} values per frame ({by_width})")
    if poses.shape[0] < 2:
        raise BadInput(f"{relpath}: only {poses.shape[0]} frame; at least 2 are needed")
    return by_width


def _betas(data: Mapping, relpath: str) -> np.ndarray:
    if "betas" not in data:
        raise BadInput(f"{relpath}: missing key 'betas'")
    betas = np.asarray(data["betas"])
    if betas.ndim == 2 and betas.shape[0] == 1:  # some exports keep a leading batch axis
        betas = betas[0]
    if betas.ndim != 1 or betas.size == 0:
        raise BadInput(f"{relpath}: key 'betas' has shape {betas.shape}, expected (B,)")
    return _array({"betas": betas}, "betas", relpath, (betas.size,))


def _text(value: np.ndarray) -> str:
    """Decode a 0-d text or bytes array ('male' as <U4 or b'female' as |S6)."""
    v = value.item() if isinstance(value, np.ndarray) and value.ndim == 0 else value
    if isinstance(value, np.ndarray) and value.ndim == 1 and value.size == 1:
        v = value[0]
    if isinstance(v, (bytes, np.bytes_)):
        v = v.decode("utf-8", errors="replace")
    return str(v).strip()


def _gender(data: Mapping, relpath: str) -> str:
    if "gender" not in data:
        raise BadInput(f"{relpath}: missing key 'gender'")
    raw = _text(data["gender"])
    gender = _GENDERS.get(raw.lower())
    if gender is None:
        raise BadInput(f"{relpath}: key 'gender' is {raw!r}; expected male, female or neutral")
    return gender


def _fps(data: Mapping, relpath: str) -> float:
    key = next((k for k in _FPS_KEYS if k in data), None)
    if key is None:
        raise BadInput(f"{relpath}: no frame rate (neither 'mocap_framerate' nor "
                       "'mocap_frame_rate'); add it or set an fps override for the subset")
    try:
        fps = float(np.asarray(data[key], dtype=np.float64).reshape(-1)[0])
    except (TypeError, ValueError, IndexError):
        raise BadInput(f"{relpath}: key '{key}' is not a number") from None
    if not np.isfinite(fps) or not MIN_FPS <= fps <= MAX_FPS:
        raise BadInput(f"{relpath}: key '{key}' = {fps} Hz is outside {MIN_FPS:g}..{MAX_FPS:g} "
                       "Hz; set an fps override for the subset if the file is right")
    return fps


# ---------------------------------------------------------------- one input, opened once

#: how the reasons of inputs that vanished or changed during a run begin: a task that
#: recorded one is redone by the next run (``resume.part_problem``)
VANISHED = "file vanished during the run"
CHANGED = "file changed during the run"
MID_RUN = (VANISHED, CHANGED)


class InputChanged(BadInput):
    """An input vanished, changed or stopped being a regular file during the run: what
    was read (if anything) is not the bytes the run listed."""


@dataclass(frozen=True)
class OpenedInput:
    """An input open for reading, with the size and sha256 of the bytes it holds.

    Parameters
    ----------
    stream : BinaryIO, the open regular file (read it from offset 0)
    bytes : int, its size, counted while hashing
    sha256 : str, hex sha256 of those bytes
    """

    stream: BinaryIO
    bytes: int
    sha256: str


def _state(stream: BinaryIO) -> tuple[int, int]:
    """(size, modification time in ns) of an open file: what a writer changes."""
    info = os.fstat(stream.fileno())
    return info.st_size, info.st_mtime_ns


@contextlib.contextmanager
def open_input(path: str | Path, relpath: str, sha256: str | None = None
               ) -> Iterator[OpenedInput]:
    """An input opened once, never blocking (``files.open_regular``), and hashed through
    the descriptor it is then read through; InputChanged (its message after the path
    begins with ``VANISHED`` or ``CHANGED``) when it is gone, no longer a regular file, no
    longer the bytes that hash to `sha256` (its hash when the run listed it), or written
    to while open (a BadInput inside the block is reported as that change when there was
    one); BadInput when it cannot be opened.

    Parameters
    ----------
    path : str or Path, the file
    relpath : str, its path in the archive (the messages begin with it)
    sha256 : str or None, the hash the run recorded for it before (None: none to match)
    """
    stream = _open_listed(path, relpath)
    with stream:
        before = _state(stream)
        digest, size = sha256_stream(stream)
        if sha256 is not None and digest != sha256:
            raise InputChanged(_changed(relpath, f"sha256 {sha256[:12]}... when listed, "
                                                 f"{digest[:12]}... and {size:,} bytes when read"))
        failure = None
        try:
            yield OpenedInput(stream, size, digest)
        except BadInput as exc:  # reported as the change below when there was one
            failure = exc
        after = _state(stream)
        if size != before[0] or after != before:
            raise InputChanged(_changed(relpath, f"written to while being read: "
                                                 f"{before[0]:,} bytes when opened, "
                                                 f"{after[0]:,} after"))
        if failure is not None:
            raise failure


def _open_listed(path: str | Path, relpath: str) -> BinaryIO:
    """A listed input opened (``files.open_regular``): InputChanged when it is gone or no
    longer a regular file, BadInput when it cannot be opened."""
    try:
        return open_regular(path)
    except FileNotFoundError:
        raise InputChanged(f"{relpath}: {VANISHED} (deleted or moved after it was listed); "
                           "rerun once the archive is complete") from None
    except NotRegularFile as exc:
        raise InputChanged(f"{relpath}: {CHANGED}: now {not_regular(exc.kind)}") from None
    except OSError as exc:
        raise BadInput(f"{relpath}: cannot open the file ({exc.strerror})") from None


def _changed(relpath: str, how: str) -> str:
    return f"{relpath}: {CHANGED} ({how}); rerun once it is complete"


# ---------------------------------------------------------------- headers only


def header_frames(path: str | Path) -> tuple[int, float | None]:
    """(frames, stored frame rate or None) of an AMASS file from its npz headers only:
    no pose data is read or decompressed. Raises BadInput when the headers are unreadable
    (or the file is not a regular one: never waited on)."""
    try:
        with open_regular(path) as stream, zipfile.ZipFile(stream) as zf:
            names = set(zf.namelist())
            key = "poses.npy" if "poses.npy" in names else "root_orient.npy"
            shape = _member_header(zf, zf.getinfo(key))[0]
            fps = None
            for fk in (f"{k}.npy" for k in _FPS_KEYS):
                if fk in names:
                    if np.prod(_member_header(zf, zf.getinfo(fk))[0]) > 1:
                        raise ValueError(f"{fk} holds more than one value")  # never read
                    with zf.open(fk) as fh:
                        fps = float(np.lib.format.read_array(fh, allow_pickle=False))
        return int(shape[0]), fps
    except Exception as exc:  # any header defect: the full reader names it precisely
        raise BadInput(f"{path}: unreadable npz headers ({type(exc).__name__})") from None


# ---------------------------------------------------------------- splits and walking


def list_archive(root: str | Path, follow_symlinks_outside: bool = False) -> list[str]:
    """Sorted relative paths (POSIX) of every ``.npz`` entry under `root`, whatever it is
    (``entry_problem`` tells what is wrong with one), so every entry is accounted for.

    Symlinked folders are walked (linked subsets), each real folder once. A symlinked
    folder leading outside the root (unless `follow_symlinks_outside`) and a folder that
    cannot be listed are not walked but listed as ``"<relpath>/"`` entries."""
    root = Path(root)
    if not root.is_dir():
        raise BadInput(f"{root}: archive root is not a folder; pass --input ROOT")
    root_real = os.path.realpath(root)
    out, seen = [], set()

    def relative(path: str) -> str:
        return Path(os.path.relpath(path, root)).as_posix()

    def unlistable(error: OSError) -> None:
        if error.filename and os.path.abspath(error.filename) != os.path.abspath(root):
            out.append(relative(error.filename) + "/")

    for dirpath, dirnames, filenames in os.walk(root, followlinks=True, onerror=unlistable):
        real = os.path.realpath(dirpath)
        if real in seen:  # a link cycle: do not walk it twice
            dirnames.clear()
            continue
        seen.add(real)
        keep = []
        for name in sorted(dirnames):
            full = os.path.join(dirpath, name)
            if os.path.islink(full) and not follow_symlinks_outside and \
                    not _inside(os.path.realpath(full), root_real):
                out.append(relative(full) + "/")
            else:
                keep.append(name)
        dirnames[:] = keep
        out += [relative(os.path.join(dirpath, n)) for n in filenames if n.endswith(".npz")]
    return sorted(out)


def _inside(path: str, folder: str) -> bool:
    return os.path.commonpath([path, folder]) == folder


#: the reason of an entry gone between the listing and the look at it
VANISHED_WHEN_LISTED = "file vanished while the archive was listed"


def display_relpath(relpath: str) -> str:
    """`relpath` as valid text: bytes of a non-UTF-8 name shown as ``\\xNN`` escapes."""
    return relpath.encode("utf-8", "surrogateescape").decode("utf-8", "backslashreplace")


def entry_problem(root: str | Path, relpath: str,
                  follow_symlinks_outside: bool = False) -> str | None:
    """Why an archive entry cannot be read as an input (None: a regular, readable file
    inside the root, or a symlink to one when allowed). Opens nothing: FIFOs, sockets and
    devices are refused by their type, before anything could block on them."""
    root_real = os.path.realpath(root)
    path = os.path.join(root, relpath.rstrip("/"))
    if relpath.endswith("/"):
        if os.path.islink(path):
            return (f"symlinked folder leads outside the archive root (to "
                    f"{os.path.realpath(path)}); set follow_symlinks_outside: true to read it")
        return "folder cannot be listed (permission denied?); fix its permissions"
    if display_relpath(relpath) != relpath:
        return "file name is not valid UTF-8; rename the file"
    try:
        info = os.stat(path)
    except FileNotFoundError:
        return "dangling symlink: its target does not exist" if os.path.islink(path) else \
            VANISHED_WHEN_LISTED
    except OSError as error:
        if error.errno == errno.ELOOP:
            return "symlink loop: the link leads back to itself"
        return f"cannot stat the file ({error.strerror})"
    target = os.path.realpath(path)
    if not follow_symlinks_outside and not _inside(target, root_real):
        return (f"symlink leads outside the archive root (to {target}); set "
                "follow_symlinks_outside: true to read it")
    if not stat.S_ISREG(info.st_mode):
        return not_regular(file_kind(info.st_mode))
    if not os.access(path, os.R_OK):
        return "unreadable file (permission denied); fix its permissions"
    return None


def iter_archive(root: str | Path, splits: Mapping | None = None,
                 relpaths: list[str] | None = None,
                 follow_symlinks_outside: bool = False) -> Iterator[Motion | Skipped]:
    """Yield a Motion or a Skipped (with a one-line reason) for every ``.npz`` entry under
    `root` (see ``list_archive``), in sorted order. Never raises for a bad entry."""
    root = Path(root)
    listed = list_archive(root, follow_symlinks_outside) if relpaths is None else relpaths
    for rel in listed:
        problem = entry_problem(root, rel, follow_symlinks_outside)
        if problem:
            yield Skipped(display_relpath(rel), problem)
            continue
        subset = PurePosixPath(rel).parts[0] if "/" in rel else ""
        split = assign_split(subset, splits)
        if split == SKIP:
            yield Skipped(rel, skip_reason(subset, splits or {}))
            continue
        try:
            yield read_motion(root / rel, root=root, split=split)
        except BadInput as exc:
            yield Skipped(rel, input_reason(str(exc), rel))
        except Exception as exc:  # a reader bug must not kill a 40-hour run: record it
            yield Skipped(rel, f"unexpected error reading file: {type(exc).__name__}: {exc}")
