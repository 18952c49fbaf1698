"""Human3.6M in the widely used prepared files, as clips for fine-tuning and evaluation.

- ``data_3d_h36m.npz``: ``positions_3d`` = {subject: {action: (T, 32, 3) world metres}};
  the 17 kept joints are rows [0, 1, 2, 3, 6, 7, 8, 12, 13, 14, 15, 17, 18, 19, 25, 26, 27]
  (the h36m17 order).
- 2D detections such as ``data_2d_h36m_cpn_ft_h36m_dbb.npz``: ``positions_2d`` =
  {subject: {action: [4 x (T', 17, 2) pixels]}} in the camera order of the calibration,
  T' >= T (trimmed to T), and ``metadata``.
Both hold pickled dicts; they are read through a restricted unpickler that admits numpy
arrays and plain containers only. Subjects S1, S5, S6, S7, S8 are ``train``, S9 and S11
``test``. Each (subject, action, camera) becomes one clip in that camera's frame (the real
camera, no virtual placement); 2D comes from the detections or, without them, from the
projection of the 3D joints.
"""

from __future__ import annotations

import hashlib
import math
import zipfile
import zlib
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from ..body.pickles import load_restricted
from ..cameras import Rig, load_rig
from ..errors import BadInput
from ..records import Clip
from .amass import ReadLimits

KEPT_JOINTS = [0, 1, 2, 3, 6, 7, 8, 12, 13, 14, 15, 17, 18, 19, 25, 26, 27]
TRAIN_SUBJECTS = ("S1", "S5", "S6", "S7", "S8")
TEST_SUBJECTS = ("S9", "S11")
FPS = 50.0


_REQUIRED = object()


def read_npz_object(path: str | Path, key: str, *, limits: ReadLimits = ReadLimits(),
                    default: Any = _REQUIRED) -> Any:
    """``np.load(path, allow_pickle=True)[key].item()`` without running arbitrary pickles
    or inflating a deflate bomb: the member's decompressed size (zip directory) and, for
    a plain array, its ``.npy`` header are checked against `limits` before anything is
    decompressed; an object payload goes through the restricted unpickler, and the arrays
    it holds, counted each time they are referenced, must fit the same limit.

    Parameters
    ----------
    path : str or Path, the ``.npz``
    key : str, the member (``positions_2d``, ``metadata``, ...)
    limits : ReadLimits (``max_array_bytes``: decompressed bytes of the member)
    default : returned when the file has no `key` (else BadInput names the key)
    """
    path = Path(path)
    try:
        with zipfile.ZipFile(path) as zf:
            try:
                info = zf.getinfo(f"{key}.npy")
            except KeyError:
                if default is not _REQUIRED:
                    return default
                raise BadInput(f"{path}: no key '{key}'") from None
            _check_bytes(path, key, info.file_size, limits)
            with zf.open(info) as fh:
                major, _ = np.lib.format.read_magic(fh)
                header = np.lib.format.read_array_header_1_0 if major == 1 else \
                    np.lib.format.read_array_header_2_0
                shape, _, dtype = header(fh)
                if not dtype.hasobject:
                    _check_bytes(path, key, math.prod(shape) * dtype.itemsize, limits)
                    with zf.open(info) as whole:
                        return np.lib.format.read_array(whole, allow_pickle=False)
                value = load_restricted(fh, max_array_bytes=limits.max_array_bytes)
    except BadInput:
        raise
    except (zipfile.BadZipFile, OSError, EOFError, ValueError, zlib.error) as exc:
        raise BadInput(f"{path}: not a readable .npz ({exc})") from None
    except Exception as exc:  # an UnpicklingError names the forbidden object
        raise BadInput(f"{path}: key '{key}': {exc}") from None
    if isinstance(value, np.ndarray) and value.dtype == object and value.shape == ():
        value = value.item()
    _check_bytes(path, key, _held_bytes(value, limits.max_array_bytes), limits, "held")
    return value


def _check_bytes(path: Path, key: str, size: int, limits: ReadLimits,
                 what: str = "decompressed") -> None:
    if size > limits.max_array_bytes:
        held = " (its arrays counted each time they are referenced)" if what == "held" else ""
        raise BadInput(f"{path}: key '{key}' is {size / 2**20:,.1f} MiB {what}{held}, more "
                       f"than max_array_mb = {limits.max_array_bytes / 2**20:,.1f} MiB; "
                       "refused before reading it (raise --max-array-mb if the file is right)")


def _held_bytes(value: Any, stop: int) -> int:
    """Bytes of the arrays in `value` (dicts, lists, object arrays), each counted every
    time it is referenced: a pickle can name one array a million times in a few bytes,
    and every reference is a copy once converted. Counting stops past `stop`."""
    total, todo = 0, [value]
    while todo and total <= stop:
        item = todo.pop()
        # a container counts 1 KiB: a billion references to an empty list is no file either
        total += 1024 if isinstance(item, dict | list | tuple) else 0
        if isinstance(item, np.ndarray):
            if item.dtype.hasobject:
                todo.extend(item.ravel().tolist())
            else:
                total += item.nbytes
        elif isinstance(item, dict):
            todo.extend(item.values())
        elif isinstance(item, list | tuple):
            todo.extend(item)
    return total


def subject_actions(data: Any, path: str | Path, key: str) -> Iterator[tuple[str, str, Any]]:
    """(subject, action, value) of a prepared file's ``{subject: {action: value}}`` (keys
    as text, in the file's order); BadInput naming the file and the key when a level is
    not a dict or is empty.

    Parameters
    ----------
    data : what ``read_npz_object(path, key)`` returned
    path : the file, for messages; key : its member (``positions_3d``, ``positions_2d``)
    """
    if not isinstance(data, dict) or not data:
        what = "empty" if isinstance(data, dict) else f"a {type(data).__name__}"
        raise BadInput(f"{path}: key '{key}' is {what}; expected a dict {{subject: {{action: "
                       "...}}")
    for subject, actions in data.items():
        if not isinstance(actions, dict) or not actions:
            what = "empty" if isinstance(actions, dict) else f"a {type(actions).__name__}"
            raise BadInput(f"{path}: key '{key}' [{subject!r}] is {what}; expected a dict "
                           "{action: ...} per subject")
        for action, value in actions.items():
            yield str(subject), str(action), value


def frame_spans(frames: np.ndarray, most: int = 4) -> str:
    """Frame indices as text, runs joined: ``"3-7, 40, 101-120 and 2 more runs"``.

    Parameters
    ----------
    frames : (K,) int, increasing frame indices
    most : runs written out
    """
    frames = np.asarray(frames, dtype=np.int64)
    breaks = np.flatnonzero(np.diff(frames) != 1) + 1
    runs = [(int(r[0]), int(r[-1])) for r in np.split(frames, breaks) if len(r)]
    text = ", ".join(f"{a}-{b}" if b > a else f"{a}" for a, b in runs[:most])
    return text + (f" and {len(runs) - most} more runs" if len(runs) > most else "")


def finite_frames(array: np.ndarray, where: str,
                  fix: str = "the file is damaged, or they must be filled or cut first"
                  ) -> np.ndarray:
    """`array` (T, ...) when every value is finite; else BadInput naming `where`, the
    frames (``frame_spans``) and `fix`."""
    bad = np.flatnonzero(~np.isfinite(array).reshape(len(array), -1).all(axis=1))
    if len(bad):
        raise BadInput(f"{where}: NaN or infinite values in {len(bad)} of {len(array)} frames "
                       f"({frame_spans(bad)}); {fix}")
    return array


def real_array(value: Any, where: str, what: str) -> np.ndarray:
    """`value` as a float64 array when it holds real numbers (an integer or float array,
    or nested lists of them); else BadInput naming `where` and `what` was expected. A
    complex or boolean array is refused (NumPy would drop the imaginary part, or read
    True as 1), as are text, objects and ragged lists."""
    if isinstance(value, np.ndarray) and value.dtype.kind not in "iuf" and \
            value.dtype != object:
        raise BadInput(f"{where}: not an array of numbers (dtype {value.dtype}); expected "
                       f"{what}")
    try:
        return np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):  # text, objects, ragged lists
        raise BadInput(f"{where}: not an array of numbers; expected {what}") from None


def check_frames(array: np.ndarray, where: str, limits: ReadLimits) -> np.ndarray:
    """`array` (T, ...) when 0 < T <= ``limits.max_frames``; else BadInput naming `where`."""
    if not len(array):
        raise BadInput(f"{where}: 0 frames; remove the sequence or give its frames")
    if len(array) > limits.max_frames:
        raise BadInput(f"{where}: {len(array):,} frames, more than max_frames = "
                       f"{limits.max_frames:,} (raise --max-frames if the file is right)")
    return array


def load_positions_3d(path: str | Path, limits: ReadLimits = ReadLimits()
                      ) -> dict[str, dict[str, np.ndarray]]:
    """{subject: {action: (T, 17, 3) world metres}} from ``data_3d_h36m.npz``; BadInput
    naming the file and the key for another structure, 0 or too many frames (`limits`)
    or NaN / infinite values (naming the frames)."""
    data = read_npz_object(path, "positions_3d", limits=limits)
    out: dict[str, dict[str, np.ndarray]] = {}
    for subject, action, value in subject_actions(data, path, "positions_3d"):
        where = f"{path}: positions_3d {subject}/{action}"
        pos = real_array(value, where, "(T, 32, 3) metres")
        if pos.ndim != 3 or pos.shape[1] not in (17, 32) or pos.shape[2] != 3:
            raise BadInput(f"{path}: {subject}/{action} has shape {pos.shape}; expected "
                           "(T, 32, 3) or (T, 17, 3)")
        pos = check_frames(pos, where, limits)
        kept = pos[:, KEPT_JOINTS] if pos.shape[1] == 32 else pos
        # only the kept joints must be finite (an --h36m32 export leaves the others NaN)
        out.setdefault(subject, {})[action] = finite_frames(kept, where)
    return out


def load_positions_2d(path: str | Path, limits: ReadLimits = ReadLimits()
                      ) -> dict[str, dict[str, list[np.ndarray]]]:
    """{subject: {action: [4 per-camera (T', 17, 2) pixels]}} from a 2D detection file in
    the Human3.6M joint layout (``metadata.layout_name`` must say so when present);
    BadInput as for ``load_positions_3d``."""
    data = read_npz_object(path, "positions_2d", limits=limits)
    meta = read_npz_object(path, "metadata", limits=limits, default=None)
    layout = meta.get("layout_name") if isinstance(meta, dict) else None
    if layout is not None and layout != "h36m":
        raise BadInput(f"{path}: 2D joints are in the {layout!r} layout; the h36m17 order is "
                       "needed (convert the detections first)")
    out: dict[str, dict[str, list[np.ndarray]]] = {}
    for s, a, value in subject_actions(data, path, "positions_2d"):
        if not isinstance(value, list | tuple):
            raise BadInput(f"{path}: positions_2d {s}/{a} is a {type(value).__name__}; "
                           "expected a list of 4 cameras of (T, 17, 2) pixels")
        views = [real_array(v, f"{path}: positions_2d {s}/{a} camera {ci}", "(T, 17, 2) pixels")
                 for ci, v in enumerate(value)]
        if len(views) != 4 or any(v.ndim != 3 or v.shape[1:] != (17, 2) for v in views):
            shapes = [v.shape for v in views]
            raise BadInput(f"{path}: {s}/{a} holds {shapes}; expected 4 cameras of "
                           "(T, 17, 2) pixels")
        for ci, v in enumerate(views):
            where = f"{path}: positions_2d {s}/{a} camera {ci}"
            finite_frames(check_frames(v, where, limits), where)
        out.setdefault(s, {})[a] = views
    return out


def subject_cameras(rig: Rig, subject: str) -> list:
    """The cameras of `subject` in `rig` (named ``<subject>/<camera>``), in its order;
    BadInput when it has none."""
    cams = [c for c in rig.cameras if c.name.split("/")[0] == subject]
    if not cams:
        raise BadInput(f"rig {rig.name!r} has no cameras for subject {subject}")
    return cams


def h36m_clips(positions_3d: dict, positions_2d: dict | None = None, rig: Rig | None = None,
               source: str = "data_3d_h36m.npz") -> list[Clip]:
    """One clip per (subject, action, camera), sorted; 3D in the camera frame (metres)."""
    rig = rig or load_rig("h36m")
    clips = []
    for subject in sorted(positions_3d):
        cams = subject_cameras(rig, subject)
        for action in sorted(positions_3d[subject]):
            clips += h36m_sequence_clips(positions_3d, positions_2d, subject, action, cams,
                                         source)
    return clips


def h36m_sequence_clips(positions_3d: dict, positions_2d: dict | None, subject: str,
                        action: str, cams: list, source: str = "data_3d_h36m.npz"
                        ) -> list[Clip]:
    """The clips of one (subject, action), one per camera; BadInput when the 2D detections
    lack it or are shorter than its 3D.

    Parameters
    ----------
    positions_3d : {subject: {action: (T, 32, 3) float}}, world metres (``load_positions_3d``)
    positions_2d : {subject: {action: [C x (T', 17, 2) float]}}, pixels, or None (projected)
    subject, action : str, the sequence
    cams : list of Camera, the subject's C cameras in the calibration's order
        (``subject_cameras``)
    source : str, the 3D file's name (in each clip's ``relpath``)
    """
    split = "test" if subject in TEST_SUBJECTS else "train"
    world = positions_3d[subject][action]
    views = None if positions_2d is None else positions_2d.get(subject, {}).get(action)
    if positions_2d is not None and views is None:
        raise BadInput(f"2D detections lack {subject}/{action}")
    clips = []
    for ci, cam in enumerate(cams):
        j3d = cam.world_to_camera(world)
        j2d = cam.project(j3d) if views is None else views[ci][: len(world)]
        if len(j2d) < len(world):
            raise BadInput(f"2D detections of {subject}/{action} camera {cam.name} "
                           f"have {len(j2d)} frames, the 3D {len(world)}")
        clips.append(Clip(
            clip_id=f"{subject}/{action}#{cam.name.split('/')[-1]}",
            relpath=f"{source}#{subject}/{action}", subset="Human3.6M",
            subject=subject, sequence=action, split=split, gender="",
            model_type="", fps=FPS, joint_set="h36m17", camera=cam.to_dict(),
            placement={"camera_name": cam.name, "yaw_rad": 0.0,
                       "offset_m": [0.0, 0.0, 0.0], "frame_start": 0,
                       "frame_stop": len(world), "attempts": 0},
            joints_3d_camera=j3d.astype(np.float32),
            joints_2d=np.asarray(j2d, dtype=np.float32)))
    return clips


def array_digest(*arrays: np.ndarray) -> str:
    h = hashlib.sha256()
    for a in arrays:
        h.update(np.ascontiguousarray(a, dtype=np.float64).tobytes())
    return h.hexdigest()
