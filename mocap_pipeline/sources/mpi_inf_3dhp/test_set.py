"""MPI-INF-3DHP test set: ``<ROOT>/TS<n>/annot_data.mat`` (MATLAB v7.3, i.e. HDF5) as clips.

Arrays read: ``annot3`` (camera-frame 3D, millimetres) or, as a labelled choice,
``univ_annot3`` (the same poses scaled to the "universal" Human3.6M-height skeleton;
publications differ in which one they score), ``annot2`` (pixels) and ``valid_frame``;
17 joints in the test-set order (joint set ``mpi_inf_3dhp17``). MATLAB
stores arrays transposed, so axes are found by size (17 joints, 3 or 2 coordinates,
singletons dropped) rather than assumed. Invalid frames split a sequence into clips of
valid runs. Cameras: TS1-TS4 the 2048 x 2048 studio camera, TS5-TS6 the 1920 x 1080
outdoor camera, as in the published test-set calibration; the data is already in the
camera frame, so the stored camera has R = I, t = 0.

Rates (``SEQUENCE_FPS``): TS1-TS4 (studio) are 25 Hz, TS5-TS6 (outdoor) 50 Hz (the
paper: "some test-set videos are at 50 Hz", which are TS5 and TS6).
Every clip keeps its sequence's full rate: the model sees 25 Hz (the scorer,
``uplift.evaluate`` with protocol ``3dhp``, takes the frames of TS5-TS6 whose index in
the recording is even), and the 50 Hz sequences are scored on every valid frame after
upsampling the predictions, which needs their full-rate ground truth and each clip's
first frame in the recording (``placement.frame_start``).
"""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np

from ...cameras import Camera, load_rig
from ...errors import BadInput
from ...records import Clip

NUM_JOINTS = 17
SEQUENCES = tuple(f"TS{i}" for i in range(1, 7))
#: each test sequence's frame rate, Hz
SEQUENCE_FPS = {"TS1": 25.0, "TS2": 25.0, "TS3": 25.0, "TS4": 25.0, "TS5": 50.0, "TS6": 50.0}
#: the rate the model sees
MODEL_FPS = 25.0
ANNOT3_CHOICES = ("annot3", "univ_annot3")


def _frames_joints_coords(array: np.ndarray, coords: int, where: str) -> np.ndarray:
    """(T, 17, coords) from a MATLAB array with those axes in any order (plus singletons)."""
    a = np.squeeze(np.asarray(array, dtype=np.float64))
    if a.ndim != 3:
        raise BadInput(f"{where}: shape {a.shape} has no (frames, 17, {coords}) axes")
    # the coordinate axis is first (MATLAB order) or last; the joint axis sits next to it,
    # so T == 17 frames cannot be mistaken for the joints
    for c_axis, j_axis, t_axis in ((2, 1, 0), (0, 1, 2)):
        if a.shape[c_axis] == coords and a.shape[j_axis] == NUM_JOINTS:
            return np.transpose(a, (t_axis, j_axis, c_axis))
    raise BadInput(f"{where}: shape {a.shape} has no (frames, 17, {coords}) axes")


def read_test_sequence(path: str | Path, annot3: str = "annot3") -> dict[str, np.ndarray]:
    """{'joints_3d_camera_m': (T, 17, 3), 'joints_2d_px': (T, 17, 2), 'valid': (T,) bool};
    the 3D from `annot3` (``annot3`` or ``univ_annot3``), mm -> metres."""
    path = Path(path)
    if annot3 not in ANNOT3_CHOICES:
        raise ValueError(f"annot3 must be one of {ANNOT3_CHOICES}, got {annot3!r}")
    try:
        with h5py.File(path, "r") as f:
            missing = [k for k in (annot3, "annot2", "valid_frame") if k not in f]
            if missing:
                raise BadInput(f"{path}: missing {', '.join(missing)} (not an annot_data.mat "
                               "of the MPI-INF-3DHP test set)")
            j3d = _frames_joints_coords(f[annot3][()], 3, f"{path}: {annot3}") / 1000.0
            j2d = _frames_joints_coords(f["annot2"][()], 2, f"{path}: annot2")
            valid = np.asarray(f["valid_frame"][()]).reshape(-1) > 0
    except OSError as exc:
        raise BadInput(f"{path}: not a MATLAB v7.3 / HDF5 file ({exc})") from None
    if not (len(j3d) == len(j2d) == len(valid)):
        raise BadInput(f"{path}: annot3, annot2 and valid_frame have {len(j3d)}, {len(j2d)} "
                       f"and {len(valid)} frames")
    return {"joints_3d_camera_m": j3d, "joints_2d_px": j2d, "valid": valid}


def read_test_activities(path: str | Path) -> np.ndarray:
    """(T,) int64 ``activity_annotation`` of a test sequence's ``annot_data.mat``: each
    frame's activity, 1-7 (the dataset's evaluation scripts name them; their activity-wise
    tables use them); BadInput when the file or the key is missing."""
    path = Path(path)
    try:
        with h5py.File(path, "r") as f:
            if "activity_annotation" not in f:
                raise BadInput(f"{path}: no activity_annotation (not an annot_data.mat of "
                               "the MPI-INF-3DHP test set, or an edited copy)")
            labels = np.asarray(f["activity_annotation"][()], dtype=np.float64).reshape(-1)
    except OSError as exc:
        raise BadInput(f"{path}: not a MATLAB v7.3 / HDF5 file ({exc})") from None
    return np.rint(labels).astype(np.int64)


def sequence_camera(sequence: str) -> Camera:
    """The published camera of a test sequence, in its own frame (R = I, t = 0)."""
    rig = load_rig("mpi_inf_3dhp")
    name = "TS5-6/outdoor" if sequence in ("TS5", "TS6") else "TS1-4/camera8"
    cam = rig.camera(name).to_dict()
    return Camera.from_dict(dict(cam, R=np.eye(3).tolist(), t=[0.0, 0.0, 0.0]))


def valid_runs(valid: np.ndarray, min_frames: int = 1) -> list[tuple[int, int]]:
    """[start, stop) ranges of consecutive valid frames, at least `min_frames` long."""
    edges = np.diff(np.concatenate([[0], valid.astype(np.int8), [0]]))
    starts, stops = np.nonzero(edges == 1)[0], np.nonzero(edges == -1)[0]
    return [(int(a), int(b)) for a, b in zip(starts, stops, strict=True) if b - a >= min_frames]


def clips_of_test_set(root: str | Path, min_frames: int = 1,
                      annot3: str = "annot3") -> list[Clip]:
    """Clips of every ``TS*/annot_data.mat`` under `root` (split ``test``), each at its
    sequence's full rate (``SEQUENCE_FPS``; the files do not state it); 3D from
    `annot3` (``annot3`` or ``univ_annot3``)."""
    root = Path(root)
    clips = []
    for seq in sequences_of_test_set(root):
        clips += clips_of_test_sequence(root, seq, min_frames, annot3)[0]
    return clips


def sequences_of_test_set(root: str | Path) -> list[str]:
    """The sequences (``TS1`` ...) whose ``annot_data.mat`` is under `root`, in order;
    BadInput when there is none."""
    root = Path(root)
    found = [s for s in SEQUENCES if (root / s / "annot_data.mat").is_file()]
    if not found:
        raise BadInput(f"{root}: no TS1..TS6/annot_data.mat (MPI-INF-3DHP test set root)")
    return found


def clips_of_test_sequence(root: str | Path, seq: str, min_frames: int = 1,
                        annot3: str = "annot3") -> tuple[list[Clip], int]:
    """The clips of one test sequence (its valid runs) and its recording's frame count.

    Parameters
    ----------
    root : str or Path, the folder holding ``TS1`` ... ``TS6``
    seq : str, the sequence (``TS1`` ...)
    min_frames : int, the shortest run of valid frames that makes a clip
    annot3 : str, the 3D: ``annot3`` (camera-frame mm) or ``univ_annot3``
    """
    data = read_test_sequence(Path(root) / seq / "annot_data.mat", annot3)
    cam = sequence_camera(seq)
    clips = []
    for a, b in valid_runs(data["valid"], min_frames):
        clips.append(Clip(
            clip_id=f"{seq}#{a}-{b}", relpath=f"{seq}/annot_data.mat", subset="MPI-INF-3DHP",
            subject=seq, sequence=seq, split="test", gender="", model_type="",
            fps=SEQUENCE_FPS[seq], joint_set="mpi_inf_3dhp17", camera=cam.to_dict(),
            placement={"camera_name": cam.name, "yaw_rad": 0.0, "offset_m": [0.0, 0.0, 0.0],
                       "frame_start": a, "frame_stop": b, "attempts": 0},
            joints_3d_camera=data["joints_3d_camera_m"][a:b].astype(np.float32),
            joints_2d=data["joints_2d_px"][a:b].astype(np.float32)))
    return clips, len(data["valid"])
