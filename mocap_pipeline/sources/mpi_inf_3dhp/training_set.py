"""MPI-INF-3DHP training set: ``<ROOT>/S1..S8/Seq1..Seq2/annot.mat`` + ``camera.calibration``.

Facts used, and where they come from (the dataset's own release unless noted):

- ``annot.mat`` is a MATLAB v5 file (read with ``scipy.io.loadmat``, the ``3dhp`` extra).
  Its README ("Training Set Details"): ``annot2``, ``annot3`` and ``univ_annot3`` hold one
  cell per camera; each cell is (F, 28*2) or (F, 28*3), one row per frame, laid out
  ``x1 y1 x2 y2 ...`` / ``x1 y1 z1 x2 y2 z2 ...``. ``annot3`` is in that camera's frame in
  mm and reprojects onto ``annot2`` (pixels); ``univ_annot3`` is scaled to the "universal"
  skeleton and does not. ``cameras`` gives the camera of each cell, **indexed from 0**;
  ``frames`` the frame number of each row. ``loadmat`` returns a cell array as an object
  array, (14, 1) for the released files (a column), each element the (F, 56) matrix.
- Valid frames: the README warns that "some sequences have a few frames missing at the
  end but annotations still available", and says to read only the first F rows, F from
  ``mpii_get_sequence_info`` (``util/`` of the dataset's code). That function also gives
  the rates: S1/Seq2, S3 and S5 at 50 Hz, the rest 25 Hz (``SEQUENCE_INFO``; the MATLAB
  source sets ``fps = 50`` for S3 and S5 above the ``case`` lines, as every public port
  reads it). The training set has no ``valid_frame`` field (the test set has). A frame is
  kept here when it is one of those F, and its chosen 17 joints are finite and in front of
  the camera (z > 0; the corpus schema's depth check). 2D outside the image is kept, as
  the common loaders keep it (the shards mark the 2D ``annotated``).
- Joints: ``mpii_get_joint_set('relevant')`` picks 17 of the 28, **1-based**:
  ``[8, 6, 15, 16, 17, 10, 11, 12, 24, 25, 26, 19, 20, 21, 5, 4, 7]``, which is the test
  set's order (joint set ``mpi_inf_3dhp17``).
- Cameras: ``mpii_get_camera_set('vnect')`` = 0, 1, 2, 4, 5, 6, 7, 8 ("chest high, knee
  high and 2 cameras angled down"), the set of VNect and of the VideoPose3D-family 3DHP
  converters (PoseFormer, P-STMO, MixSTE, MotionAGFormer ``data_to_npz_3dhp.py``; mmpose's
  preprocessing): the views that resemble the test set's (TS1-TS4 were filmed by camera 8,
  at chest height). The three ceiling cameras (11-13) look straight down and camera 3 and
  9-10 are the other high / angled views, left out by that convention.
- Rate: the paper samples all recordings to 25 Hz (``fps``), here on each sequence's own
  clock: output frame k is source frame ``k * fps_in / fps_out`` (every 2nd frame of a
  50 Hz sequence), interpolated linearly where that is not a whole frame.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ...cameras import Camera
from ...errors import BadInput
from ...records import Clip
from ...resample import lerp_frames, nominal_rate
from .calibration import TRAINING_CAMERAS, read_3dhp_calibration

SUBJECTS = tuple(f"S{i}" for i in range(1, 9))
SEQUENCES = ("Seq1", "Seq2")
#: (video frames F, frame rate Hz) per sequence, from mpii_get_sequence_info.m
SEQUENCE_INFO: dict[tuple[str, str], tuple[int, float]] = {
    ("S1", "Seq1"): (6416, 25.0), ("S1", "Seq2"): (12430, 50.0),
    ("S2", "Seq1"): (6502, 25.0), ("S2", "Seq2"): (6081, 25.0),
    ("S3", "Seq1"): (12488, 50.0), ("S3", "Seq2"): (12283, 50.0),
    ("S4", "Seq1"): (6171, 25.0), ("S4", "Seq2"): (6675, 25.0),
    ("S5", "Seq1"): (12820, 50.0), ("S5", "Seq2"): (12312, 50.0),
    ("S6", "Seq1"): (6188, 25.0), ("S6", "Seq2"): (6145, 25.0),
    ("S7", "Seq1"): (6239, 25.0), ("S7", "Seq2"): (6320, 25.0),
    ("S8", "Seq1"): (6468, 25.0), ("S8", "Seq2"): (6054, 25.0),
}
#: the 28 joints of annot.mat (mpii_get_joint_set('all'))
ALL_JOINTS = (
    "spine3", "spine4", "spine2", "spine", "pelvis", "neck", "head", "head_top",
    "left_clavicle", "left_shoulder", "left_elbow", "left_wrist", "left_hand",
    "right_clavicle", "right_shoulder", "right_elbow", "right_wrist", "right_hand",
    "left_hip", "left_knee", "left_ankle", "left_foot", "left_toe",
    "right_hip", "right_knee", "right_ankle", "right_foot", "right_toe")
#: mpii_get_joint_set('relevant') as published: 1-based indices into ALL_JOINTS
RELEVANT_JOINTS_1BASED = (8, 6, 15, 16, 17, 10, 11, 12, 24, 25, 26, 19, 20, 21, 5, 4, 7)
KEPT_JOINTS = tuple(i - 1 for i in RELEVANT_JOINTS_1BASED)
ANNOT3_CHOICES = ("annot3", "univ_annot3")
TRAIN_FPS = 25.0
_SCIPY_HINT = 'reading annot.mat needs scipy: pip install "mocap-pipeline[3dhp]"'


@dataclass
class CameraTrack:
    """One camera's annotations of a sequence on the video's frame clock.

    joints_2d: (F, 17, 2) float64 pixels; joints_3d: (F, 17, 3) float64 metres, camera
    frame (x right, y down, z forward); valid: (F,) bool (see the module docstring).
    """

    camera: int
    joints_2d: np.ndarray
    joints_3d: np.ndarray
    valid: np.ndarray


def require_scipy() -> Any:
    """``scipy.io.loadmat``, or BadInput naming the extra to install."""
    try:
        from scipy.io import loadmat
    except ImportError:
        raise BadInput(_SCIPY_HINT) from None
    return loadmat


def read_annot_mat(path: str | Path, cameras: Sequence[int], annot3: str = "annot3",
                   video_frames: int | None = None) -> list[CameraTrack]:
    """The tracks of `cameras` (dataset indices, from 0) in an ``annot.mat``.

    annot3: ``annot3`` (camera frame, mm) or ``univ_annot3`` (universal skeleton, mm).
    video_frames: F, the frames the videos have; rows numbered F or later are invalid.
    Errors (BadInput) name the file and the field.
    """
    path = Path(path)
    if annot3 not in ANNOT3_CHOICES:
        raise ValueError(f"annot3 must be one of {ANNOT3_CHOICES}, got {annot3!r}")
    fields = _load_fields(path, ("annot2", annot3, "cameras", "frames"))
    index = _camera_cells(path, fields["cameras"], cameras)
    frames = _frame_numbers(path, fields["frames"])
    length = int(frames.max()) + 1 if video_frames is None else int(video_frames)
    tracks = []
    for cam in cameras:
        j2d = _cell_joints(path, "annot2", fields["annot2"], index[cam], 2, len(frames))
        j3d = _cell_joints(path, annot3, fields[annot3], index[cam], 3, len(frames)) / 1000.0
        tracks.append(_on_video_clock(cam, frames, j2d, j3d, length))
    return tracks


def _load_fields(path: Path, names: Sequence[str]) -> dict[str, np.ndarray]:
    loadmat = require_scipy()
    try:
        data = loadmat(path, variable_names=list(names))
    except NotImplementedError:  # scipy's answer to a v7.3 (HDF5) file
        raise BadInput(f"{path}: a MATLAB v7.3 file; the training set's annot.mat is "
                       "MATLAB v5 (re-save it with save(..., '-v7'))") from None
    except Exception as exc:  # scipy's parser fails on damaged files in many ways
        raise BadInput(f"{path}: not a readable MATLAB v5 file "
                       f"({type(exc).__name__}: {exc})") from None
    missing = [n for n in names if n not in data]
    if missing:
        raise BadInput(f"{path}: missing {', '.join(missing)} (not an annot.mat of the "
                       "MPI-INF-3DHP training set)")
    return {n: data[n] for n in names}


def _camera_cells(path: Path, field: np.ndarray, wanted: Sequence[int]) -> dict[int, int]:
    """{camera index: cell position} from the ``cameras`` field (0-based camera indices)."""
    ids = np.asarray(field).reshape(-1)
    if not np.issubdtype(ids.dtype, np.number) or not np.all(ids == np.round(ids)):
        raise BadInput(f"{path}: cameras: expected whole camera indices, got {ids[:5]}")
    position = {int(c): i for i, c in enumerate(ids)}
    missing = [c for c in wanted if c not in position]
    if missing:
        raise BadInput(f"{path}: cameras: no annotations for camera(s) {missing} (the file "
                       f"has {sorted(position)}); choose others with --cameras")
    return {c: position[c] for c in wanted}


def _frame_numbers(path: Path, field: np.ndarray) -> np.ndarray:
    frames = np.asarray(field).reshape(-1)
    if frames.size == 0 or not np.issubdtype(frames.dtype, np.number) or \
            np.any(frames < 0) or np.any(np.diff(frames) <= 0) or \
            not np.all(frames == np.round(frames)):
        raise BadInput(f"{path}: frames: expected increasing frame numbers from 0, got "
                       f"{frames[:5]}...")
    return frames.astype(np.int64)


def _cell_joints(path: Path, name: str, field: np.ndarray, cell: int, dims: int,
                 rows: int) -> np.ndarray:
    """(rows, 17, dims) float64 from cell `cell` of a per-camera cell array."""
    cells = np.asarray(field)
    if cells.dtype != object:
        raise BadInput(f"{path}: {name}: expected a cell array with one cell per camera, "
                       f"got a {cells.dtype} array of shape {cells.shape}")
    cells = cells.reshape(-1)
    if cell >= len(cells):
        raise BadInput(f"{path}: {name}: {len(cells)} cells, but cameras names more")
    a = np.asarray(cells[cell])
    width = 28 * dims
    if a.ndim == 2 and a.shape[1] != width and a.shape[0] == width:
        a = a.T  # a re-saved file may hold the matrix transposed (coordinates x frames)
    if a.ndim != 2 or a.shape != (rows, width) or not np.issubdtype(a.dtype, np.number):
        raise BadInput(f"{path}: {name}: cell {cell + 1} has shape {a.shape}; expected "
                       f"({rows}, {width}): one row per entry of frames, {dims} numbers "
                       "for each of 28 joints")
    return a.astype(np.float64).reshape(rows, 28, dims)[:, list(KEPT_JOINTS)]


def _on_video_clock(cam: int, frames: np.ndarray, j2d: np.ndarray, j3d: np.ndarray,
                    length: int) -> CameraTrack:
    """Rows placed at their frame numbers on a clock of `length` video frames; frames
    without a row, rows past the video, non-finite joints and joints behind the camera
    are invalid."""
    keep = frames < length
    out2, out3 = np.full((length, 17, 2), np.nan), np.full((length, 17, 3), np.nan)
    out2[frames[keep]], out3[frames[keep]] = j2d[keep], j3d[keep]
    valid = np.isfinite(out2).all(axis=(1, 2)) & np.isfinite(out3).all(axis=(1, 2))
    valid[valid] = (out3[valid, :, 2] > 0).all(axis=1)
    return CameraTrack(cam, out2, out3, valid)


def resampled_runs(valid: np.ndarray, fps_in: float, fps_out: float,
                   min_frames: int = 1) -> list[tuple[int, int, int, np.ndarray]]:
    """Runs of valid frames on the output clock: [(k0, a, b, positions)] for each run
    [a, b) of consecutive valid source frames, where output frame k0 + i sits at source
    position ``positions[i]`` = (k0 + i) * fps_in / fps_out (fractional, within
    [a, b - 1]). Runs shorter than `min_frames` output frames are dropped."""
    ratio = nominal_rate(fps_in) / nominal_rate(fps_out)
    edges = np.diff(np.concatenate([[0], valid.astype(np.int8), [0]]))
    out = []
    for a, b in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1), strict=True):
        k0 = int(np.ceil(a / ratio - 1e-9))
        k1 = int(np.floor((b - 1) / ratio + 1e-9)) + 1
        if k1 - k0 >= max(1, min_frames):
            out.append((k0, int(a), int(b), np.arange(k0, k1) * ratio))
    return out


def sequence_clips(subject: str, sequence: str, tracks: Sequence[CameraTrack],
                   cameras: dict[int, Camera], fps_in: float, fps_out: float = TRAIN_FPS,
                   min_frames: int = 1) -> list[Clip]:
    """Clips (split ``train``) of one sequence's camera tracks at `fps_out`: one per
    camera and run of valid frames; frame_start / frame_stop count output frames from
    the start of the recording (key-frames align to it)."""
    clips = []
    relpath = f"{subject}/{sequence}/annot.mat"
    for track in tracks:
        cam = cameras[track.camera]
        for k0, a, b, pos in resampled_runs(track.valid, fps_in, fps_out, min_frames):
            k1 = k0 + len(pos)
            # interpolate inside the run only: its neighbours are invalid (NaN)
            j3d, j2d = (lerp_frames(x[a:b], pos - a).astype(np.float32)
                        for x in (track.joints_3d, track.joints_2d))
            clips.append(Clip(
                clip_id=f"{subject}/{sequence}/{cam.name.split('/')[-1]}#{k0}-{k1}",
                relpath=relpath, subset="MPI-INF-3DHP", subject=subject, sequence=sequence,
                split="train", gender="", model_type="", fps=float(fps_out),
                joint_set="mpi_inf_3dhp17", camera=cam.to_dict(),
                placement={"camera_name": cam.name, "yaw_rad": 0.0,
                           "offset_m": [0.0, 0.0, 0.0], "frame_start": k0, "frame_stop": k1,
                           "attempts": 0},
                joints_3d_camera=j3d, joints_2d=j2d))
    return clips


def sequence_cameras(path: str | Path, subject: str, sequence: str,
                     cameras: Sequence[int]) -> dict[int, Camera]:
    """{camera index: Camera} from a sequence's ``camera.calibration`` (z-up world), named
    ``S1/Seq1/camera8``; BadInput names a listed camera the file lacks."""
    found = {c.name: c for c in read_3dhp_calibration(path)}
    missing = [c for c in cameras if str(c) not in found]
    if missing:
        raise BadInput(f"{path}: no camera(s) {missing} (the file has {sorted(found)}); "
                       "choose others with --cameras")
    out = {}
    for c in cameras:
        data = found[str(c)].to_dict()
        out[c] = Camera.from_dict(dict(data, name=f"{subject}/{sequence}/camera{c}"))
    return out


def parse_cameras(text: str | None) -> tuple[int, ...] | None:
    """Camera indices from ``"0,2,8"`` (0-based, as annot.mat's ``cameras``); None -> None
    (the default list). BadInput on anything else."""
    if text is None:
        return None
    try:
        cams = tuple(int(part) for part in text.split(","))
    except ValueError:
        raise BadInput(f"--cameras {text!r}: expected comma-separated camera indices 0..13, "
                       "e.g. 0,1,2,4,5,6,7,8") from None
    if not cams or len(set(cams)) != len(cams) or min(cams) < 0:
        raise BadInput(f"--cameras {text!r}: expected distinct camera indices 0..13")
    return cams


def find_sequences(root: str | Path) -> list[tuple[str, str]]:
    """(subject, sequence) of every ``S1..S8/Seq1..Seq2/annot.mat`` under `root`, in order;
    BadInput when there is none."""
    root = Path(root)
    found = [(s, q) for s in SUBJECTS for q in SEQUENCES if (root / s / q / "annot.mat").exists()]
    if not found:
        raise BadInput(f"{root}: no S1..S8/Seq1..Seq2/annot.mat (give --root the folder that "
                       "holds the MPI-INF-3DHP training subjects S1 ... S8)")
    return found


def training_sequence_clips(root: str | Path, subject: str, sequence: str,
                            cameras: Sequence[int] = TRAINING_CAMERAS,
                            annot3: str = "annot3", fps: float = TRAIN_FPS,
                            min_frames: int = 1) -> list[Clip]:
    """Clips of one training sequence (``<root>/<subject>/<sequence>/``): its annot.mat
    and camera.calibration, valid frames, resampled to `fps`. BadInput names the file."""
    folder = Path(root) / subject / sequence
    video_frames, fps_in = SEQUENCE_INFO[(subject, sequence)]
    if nominal_rate(fps) > fps_in:
        raise BadInput(f"{folder / 'annot.mat'}: source rate {fps_in:g} Hz is below the "
                       f"target {fps:g} Hz (the training set is sampled down, never up)")
    calibration = folder / "camera.calibration"
    if not calibration.is_file():
        raise BadInput(f"{calibration}: missing (each sequence folder holds its own "
                       "camera.calibration beside annot.mat)")
    cams = sequence_cameras(calibration, subject, sequence, cameras)
    tracks = read_annot_mat(folder / "annot.mat", cameras, annot3, video_frames)
    return sequence_clips(subject, sequence, tracks, cams, fps_in, fps, min_frames)
