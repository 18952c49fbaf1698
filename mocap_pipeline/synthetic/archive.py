"""Deterministic synthetic AMASS archives with plausible motions (AMASS itself is licensed).

The files use the real AMASS layouts (see ``sources/amass.py``) so the real reading code
runs in tests and in the demo. Every byte is a function of the seed: the zip entries carry
a fixed date and the arrays come from seeded generators, so a second run rewrites
identical files.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..files import npz_bytes, write_bytes
from ..rotations import axis_angle_to_matrix
from .motion import make_motion


def _betas(rng: np.random.Generator) -> np.ndarray:
    """Seeded shape (16,) with |b| < 2, later components smaller (as in real fits)."""
    scale = 0.8 / np.sqrt(1.0 + np.arange(16) / 4.0)
    return np.clip(rng.normal(0.0, 1.0, 16) * scale, -1.9, 1.9)


def _dmpls(t: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Small smooth soft-tissue coefficients (T, 8)."""
    amp = rng.uniform(0.05, 0.3, size=8)
    freq = rng.uniform(0.3, 1.5, size=8)
    phase = rng.uniform(0, 2 * np.pi, size=8)
    return amp * np.sin(2 * np.pi * freq * t[:, None] + phase)


def _gender_array(gender: str, as_bytes: bool) -> np.ndarray:
    """0-d gender as AMASS stores it: text (<U) or bytes (|S)."""
    return np.array(gender.encode("ascii")) if as_bytes else np.array(gender)


def _markers(motion: dict[str, np.ndarray], rng: np.random.Generator,
             count: int = 12) -> dict[str, np.ndarray]:
    """Marker keys some files carry (readers ignore them): markers follow the root."""
    poses, trans = motion["poses"], motion["trans"]
    root = axis_angle_to_matrix(poses[:, :3])  # (T, 3, 3)
    offsets = rng.uniform(-0.25, 0.25, size=(count, 3))
    data = trans[:, None, :] + np.einsum("tij,mj->tmi", root, offsets)
    labels = np.array([f"M{i:02d}" for i in range(count)])
    return {"marker_data": data, "marker_labels": labels,
            "vids": rng.integers(0, 6890, size=count)}


@dataclass(frozen=True)
class _Entry:
    """One file of the demo archive. release: 'smplh' (G, *_poses) or 'smplx' (*_stageii).

    flags: 'markers', 'no_dmpls', 'split' (split keys too), 'split_only', 'expression',
    'corrupt' (the first half of a valid file's bytes), 'stored' (no zip compression, like
    np.savez; the others are deflated like np.savez_compressed to keep the archive small).
    """

    relpath: str
    kind: str
    fps: float
    seconds: float
    gender: str
    as_bytes: bool = False
    release: str = "smplh"
    flags: tuple[str, ...] = ()


_DEMO: tuple[_Entry, ...] = (
    _Entry("ACCAD/Female1General_c3d/A1 - Stand_poses.npz", "stand", 120.0, 2.0, "female"),
    _Entry("ACCAD/Female1General_c3d/A2 - Sway_poses.npz", "arm_swing", 120.0, 2.5, "female",
           True),
    _Entry("CMU/01/01_01_poses.npz", "jump", 120.00004577636719, 3.0, "male", False,
           flags=("markers", "stored")),
    _Entry("CMU/02/02_01_poses.npz", "walk", 120.0, 3.5, "male", True, flags=("stored",)),
    _Entry("CMU/02/02_02_poses.npz", "walk", 120.0, 2.0, "male", True,
           flags=("corrupt", "stored")),
    _Entry("MPI_HDM05/bk/HDM_bk_03-02_01_120_poses.npz", "squat", 120.0, 3.5, "male"),
    _Entry("SFU/0005/0005_Jogging001_poses.npz", "run", 250.0, 2.0, "male", True),
    _Entry("Transitions_mocap/mazen_c3d/walk_turn_poses.npz", "turn", 120.0, 4.0, "male"),
    _Entry("TotalCapture/s1/walking2_poses.npz", "walk", 60.0, 5.0, "male"),
    _Entry("KIT/3/turn_left01_poses.npz", "turn", 100.0, 3.0, "neutral"),
    _Entry("SOMA/soma_subject1/jump_001_poses.npz", "jump", 120.0, 2.5, "female",
           flags=("no_dmpls",)),
    _Entry("BMLrub/rub001/0007_normal_walk1_stageii.npz", "walk", 120.0, 3.0, "male",
           release="smplx", flags=("split", "expression")),
    _Entry("HDM05/dg/HDM_dg_05-02_01_120_stageii.npz", "arm_swing", 120.0, 3.0, "neutral",
           release="smplx", flags=("split_only",)),
    _Entry("HDM05/dg/HDM_dg_01-01_01_120_stageii.npz", "squat", 60.0, 4.0, "female", True,
           release="smplx"),
)

#: shape-only files: (relpath, gender, as_bytes, release)
_DEMO_SHAPES = (
    ("ACCAD/Female1General_c3d/shape.npz", "female", False, "smplh"),
    ("BMLrub/rub001/rub001_stagei.npz", "male", False, "smplx"),
)

#: SMPL-X split keys and their column ranges in the packed (T, 165) poses
_SPLIT = (("root_orient", 0, 3), ("pose_body", 3, 66), ("pose_jaw", 66, 69),
          ("pose_eye", 69, 75), ("pose_hand", 75, 165))


def _smplh_file(motion: dict, rng: np.random.Generator, fps: float, gender: np.ndarray,
                betas: np.ndarray, flags: Sequence[str]) -> dict[str, np.ndarray]:
    """Arrays of an SMPL+H G release ``*_poses.npz``."""
    t = np.arange(len(motion["poses"])) / fps
    out = {"trans": motion["trans"], "gender": gender,
           "mocap_framerate": np.array(fps, dtype=np.float64), "betas": betas}
    if "no_dmpls" not in flags:
        out["dmpls"] = _dmpls(t, rng)
    out["poses"] = motion["poses"]
    if "markers" in flags:
        out.update(_markers(motion, rng))
    return out


def _smplx_file(motion: dict, rng: np.random.Generator, fps: float, gender: np.ndarray,
                betas: np.ndarray, flags: Sequence[str]) -> dict[str, np.ndarray]:
    """Arrays of an SMPL-X N/G release ``*_stageii.npz`` (packed and/or split poses)."""
    poses = motion["poses"]
    out = {"gender": gender, "surface_model_type": np.array("smplx"),
           "mocap_frame_rate": np.array(fps, dtype=np.float64),
           "mocap_time_length": np.array((len(poses) - 1) / fps, dtype=np.float64),
           "trans": motion["trans"]}
    if "split_only" not in flags:
        out["poses"] = poses
    out["betas"] = betas
    out["num_betas"] = np.array(len(betas))
    if "split" in flags or "split_only" in flags:
        out.update({key: np.ascontiguousarray(poses[:, a:b]) for key, a, b in _SPLIT})
    if "expression" in flags:
        out["expression"] = 0.1 * rng.standard_normal((len(poses), 10))
        out["num_expressions"] = np.array(10)
    return out


def _entry_bytes(entry: _Entry, seed: int) -> bytes:
    """The bytes of one demo file; seed makes each entry different but fixed."""
    rng = np.random.default_rng(seed)
    motion = make_motion(entry.kind, entry.fps, entry.seconds, seed, entry.release)
    gender = _gender_array(entry.gender, entry.as_bytes)
    build = _smplh_file if entry.release == "smplh" else _smplx_file
    arrays = build(motion, rng, entry.fps, gender, _betas(rng), entry.flags)
    data = npz_bytes(arrays, compress="stored" not in entry.flags)
    return data[: len(data) // 2] if "corrupt" in entry.flags else data


def _shape_bytes(gender: str, as_bytes: bool, release: str, seed: int) -> bytes:
    """Bytes of a shape-only file (``shape.npz`` or ``*_stagei.npz``)."""
    arrays = {"betas": _betas(np.random.default_rng(seed)),
              "gender": _gender_array(gender, as_bytes)}
    if release == "smplx":
        arrays["surface_model_type"] = np.array("smplx")
    return npz_bytes(arrays, compress=True)


def write_demo_archive(root: str | Path) -> Path:
    """Write the small fixed demo archive under root (about 3 MB); returns root as a Path.

    Holds SMPL+H G files (text and bytes genders; 60, 100, 120, 120.00004577636719 and 250 Hz;
    one with marker keys, one without dmpls, one truncated zip), SMPL-X stage-ii files (packed,
    packed + split, split only), a ``shape.npz`` and a ``*_stagei.npz``. Calling it again
    leaves identical files untouched.
    """
    root = Path(root)
    for i, entry in enumerate(_DEMO):
        write_bytes(root / entry.relpath, _entry_bytes(entry, seed=1000 + i))
    for i, (rel, gender, as_bytes, release) in enumerate(_DEMO_SHAPES):
        write_bytes(root / rel, _shape_bytes(gender, as_bytes, release, seed=2000 + i))
    return root


# ------------------------------------------------------------------ long locomotion

#: 20 to 60 s of locomotion, as real AMASS has it: straight walks and runs that leave any
#: studio, circles, and walks with turns and standing phases within a 6 m x 6 m floor
_LONG: tuple[_Entry, ...] = (
    _Entry("CMU/69/69_01_poses.npz", "walk", 120.0, 20.0, "male"),
    _Entry("CMU/09/09_01_poses.npz", "run", 120.0, 20.0, "male", True),
    _Entry("KIT/348/walking_circle01_poses.npz", "circle", 100.0, 30.0, "male"),
    _Entry("BMLmovi/Subject_11_F_MoSh/Subject_11_F_7_poses.npz", "circle", 120.0, 45.0,
           "female", True),
    _Entry("ACCAD/Male2General_c3d/General A1 - Walk With Turns_poses.npz", "wander", 120.0,
           40.0, "male"),
    _Entry("CMU/143/143_02_poses.npz", "wander", 120.0, 60.0, "female"),
    _Entry("TotalCapture/s2/walking3_poses.npz", "wander", 60.0, 50.0, "male"),
    _Entry("Eyes_Japan_Dataset/hamada/walk-06-circle-hamada_poses.npz", "circle", 120.0, 25.0,
           "neutral", True),
)


def write_long_archive(root: str | Path) -> Path:
    """Write the long-locomotion archive under root (8 SMPL+H files, 290 s); returns root.

    Straight walks and runs (20 s each), circles of 1.5-3 m radius (25-45 s) and walks
    with turns and standing phases (40-60 s), at 60, 100 and 120 Hz: what placement must
    keep in view for windows of N = 351 frames. Deterministic to the byte.
    """
    root = Path(root)
    for i, entry in enumerate(_LONG):
        write_bytes(root / entry.relpath, _entry_bytes(entry, seed=3000 + i))
    return root


# ------------------------------------------------------------------ benchmark archive

_BENCH_SUBSETS = ("ACCAD", "BMLmovi", "CMU", "KIT", "MPI_HDM05", "SFU", "Transitions_mocap",
                  "TotalCapture")
_BENCH_KINDS = ("walk", "turn", "arm_swing", "squat", "jump", "stand", "run", "walk_long")
_BENCH_GENDERS = ("male", "female", "neutral")
_SUBJECTS_PER_SUBSET = 4


def _derived_seed(*keys: int) -> int:
    """An independent 32-bit seed for a tuple of non-negative integers."""
    return int(np.random.SeedSequence(list(keys)).generate_state(1)[0])


def _bench_location(i: int) -> tuple[int, int]:
    """(subset index, subject index) of sequence i; fills every subset before reusing one."""
    n = len(_BENCH_SUBSETS)
    return i % n, (i // n) % _SUBJECTS_PER_SUBSET


def write_archive(root: str | Path, num_sequences: int, seconds: float, seed: int = 0,
                  fps_choices: Sequence[float] = (60.0, 100.0, 120.0)) -> Path:
    """Write a larger SMPL+H archive for benchmarks; returns root as a Path.

    num_sequences ``*_poses.npz`` files of `seconds` each (frame rate drawn from fps_choices,
    Hz) spread over a few real subset names with up to 4 subjects each; every subject folder
    also gets a ``shape.npz``. Deterministic in (num_sequences, seconds, seed, fps_choices).
    """
    root = Path(root)
    if num_sequences < 0 or not fps_choices:
        raise ValueError("need num_sequences >= 0 and at least one frame rate")
    for i in range(num_sequences):
        subset_i, subject_i = _bench_location(i)
        subject_seed = _derived_seed(seed, subset_i, subject_i)
        gender = _BENCH_GENDERS[(subset_i + subject_i) % 3]
        as_bytes = bool((subset_i + subject_i) % 2)
        folder = root / _BENCH_SUBSETS[subset_i] / f"subject{subject_i:02d}"
        if i < len(_BENCH_SUBSETS) * _SUBJECTS_PER_SUBSET:
            write_bytes(folder / "shape.npz", _shape_bytes(gender, as_bytes, "smplh",
                                                             subject_seed))
        seq_seed = _derived_seed(seed, 1_000_003, i)
        rng = np.random.default_rng(seq_seed)
        fps = float(fps_choices[int(rng.integers(len(fps_choices)))])
        kind = _BENCH_KINDS[i % len(_BENCH_KINDS)]
        motion = make_motion(kind, fps, seconds, seq_seed)
        betas = _betas(np.random.default_rng(subject_seed))  # one shape per subject
        arrays = _smplh_file(motion, rng, fps, _gender_array(gender, as_bytes), betas, ())
        write_bytes(folder / f"{i:05d}_{kind}_poses.npz", npz_bytes(arrays))
    return root
