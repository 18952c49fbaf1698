"""Synthetic Human3.6M prepared files in VideoPose3D's layout, made from world joints: a
target dataset for trying fine-tuning without the licensed data (``mocap-pipeline demo
--h36m``) and for the transfer benchmark (``benchmarks/bench_transfer.py``).

Each motion is put on the Human3.6M stage as its subjects are (a random heading, the mean
root within 0.3 m of the stage centre, the floor kept), cut to its longest span in which
every joint is inside all four of the subject's real calibrated cameras' images, and
projected through them with their lens. The 2D is then what a detector gives, roughly:
per-joint Gaussian noise, 2.5 px on the torso to 6 px on wrists and ankles (detectors
localise extremities worst), AR(1) over frames with rho 0.8 at 50 Hz (neighbouring
images look alike, so errors persist), and outlier bursts (0.3 % of joint-frames start
one, 3-10 frames, a Student-t offset of 3 dof and 15 px scale: the heavy tail of wrong
peaks). ``data_3d_h36m.npz`` holds 32 joints in the release's order, the 17 kept ones
real, the 15 that every reader drops set to the root.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..cameras import Camera, Rig, load_rig
from ..sources.h36m import KEPT_JOINTS, subject_cameras

#: per-joint 2D noise sigma (px), h36m17 order: hip, r leg x3, l leg x3, spine, thorax,
#: neck/nose, head, l arm x3, r arm x3
SIGMA_PX = np.array([2.5, 3, 4, 6, 3, 4, 6, 2.5, 2.5, 3, 3, 3, 4, 6, 3, 4, 6])
RHO, BURST_P, BURST_PX, BURST_FRAMES = 0.8, 0.003, 15.0, (3, 10)
#: margin (px) every joint keeps from the image border in the kept span
MARGIN_PX = 10.0


@dataclass
class PreparedFiles:
    """The files written and what they hold: 2D error against the clean projection (px),
    frames kept of the motions' frames."""

    data_3d: Path
    data_2d: Path
    stats: dict[str, float] = field(default_factory=dict)


def on_stage(joints_m: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """(T, J, 3) world joints (z up, root first) turned by a random heading about z and
    moved so that the mean root stands within 0.3 m of the stage centre (the rig's world
    origin); the floor kept."""
    yaw = rng.uniform(-np.pi, np.pi)
    c, s = np.cos(yaw), np.sin(yaw)
    turned = joints_m @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]).T
    shift = np.r_[rng.uniform(-0.3, 0.3, 2) - turned[:, 0, :2].mean(0), 0.0]
    return turned + shift


def detector_noise(frames: int, rng: np.random.Generator) -> np.ndarray:
    """(T, 17, 2) px noise: AR(1) Gaussian per joint (``SIGMA_PX``, ``RHO``) plus outlier
    bursts."""
    white = rng.normal(size=(frames, 17, 2)) * SIGMA_PX[:, None]
    noise = np.empty_like(white)
    noise[0] = white[0]
    for t in range(1, frames):  # stationary: SIGMA_PX at every frame
        noise[t] = RHO * noise[t - 1] + np.sqrt(1 - RHO ** 2) * white[t]
    for t, j in zip(*np.nonzero(rng.random((frames, 17)) < BURST_P), strict=True):
        length = rng.integers(BURST_FRAMES[0], BURST_FRAMES[1] + 1)
        noise[t:t + length, j] += BURST_PX * rng.standard_t(3, size=2)
    return noise


def in_view_span(joints_m: np.ndarray, cams: list[Camera],
                 margin_px: float = MARGIN_PX) -> slice:
    """The longest run of frames in which every joint is inside every camera's image with
    `margin_px` (a Human3.6M subject stays in all four views; walks that leave are cut)."""
    ok = np.all([c.visible(c.world_to_camera(joints_m), margin_px).all(-1) for c in cams], 0)
    edges = np.flatnonzero(np.diff(np.r_[0, ok.astype(np.int8), 0]))
    starts, stops = edges[::2], edges[1::2]
    if not len(starts):
        return slice(0, 0)
    best = int(np.argmax(stops - starts))
    return slice(int(starts[best]), int(stops[best]))


def staged_motions(motions: dict[str, dict[str, np.ndarray]], rig: Rig,
                   rng: np.random.Generator, min_frames: int
                   ) -> dict[str, dict[str, np.ndarray]]:
    """{subject: {action: (T', 17, 3)}}: each motion on the stage (``on_stage``) and cut to
    its in-view span in the subject's cameras; spans shorter than `min_frames` dropped."""
    out: dict[str, dict[str, np.ndarray]] = {}
    for subject, actions in motions.items():
        cams = subject_cameras(rig, subject)
        out[subject] = {}
        for action, joints in actions.items():
            staged = on_stage(np.asarray(joints, dtype=np.float64), rng)
            staged = staged[in_view_span(staged, cams)]
            if len(staged) >= min_frames:
                out[subject][action] = staged
    return out


def write_prepared(motions: dict[str, dict[str, np.ndarray]], folder: str | Path, *,
                   keep: tuple[str, ...] | None = None, seed: int = 5,
                   min_frames: int = 61) -> PreparedFiles:
    """Write ``data_3d_h36m.npz`` and ``data_2d_h36m_det.npz`` (VideoPose3D's layout,
    ``mocap-pipeline h36m`` reads them) of `motions` into `folder`.

    Parameters
    ----------
    motions : {subject ("S1" .. "S11"): {action: (T, 17, 3) float, m, world, h36m17}}
    folder : str or Path, created if missing
    keep : subjects written (None: all); every subject is drawn, so a subject's data
        does not depend on `keep`
    seed : int, the staging and noise draws
    min_frames : int, in-view spans shorter than this are dropped (a training window)
    """
    rng, rig = np.random.default_rng(seed), load_rig("h36m")
    staged = staged_motions(motions, rig, rng, min_frames)  # every stage draw, then noise
    pos3d: dict[str, dict[str, np.ndarray]] = {}
    pos2d: dict[str, dict[str, list[np.ndarray]]] = {}
    errors = []
    for subject, actions in staged.items():
        for action, joints in actions.items():
            full = np.repeat(joints[:, :1], 32, axis=1)
            full[:, KEPT_JOINTS] = joints
            views = []
            for cam in subject_cameras(rig, subject):
                clean = cam.project_world(joints)
                noisy = clean + detector_noise(len(joints), rng)
                errors.append(np.linalg.norm(noisy - clean, axis=-1).ravel())
                views.append(noisy.astype(np.float32))
            if keep is None or subject in keep:
                pos3d.setdefault(subject, {})[action] = full.astype(np.float32)
                pos2d.setdefault(subject, {})[action] = views
    kept = sum(len(j) for a in staged.values() for j in a.values())
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    p3, p2 = folder / "data_3d_h36m.npz", folder / "data_2d_h36m_det.npz"
    np.savez(p3, positions_3d=np.array(pos3d, dtype=object))
    np.savez(p2, positions_2d=np.array(pos2d, dtype=object),
             metadata=np.array({"layout_name": "h36m", "num_joints": 17}, dtype=object))
    e = np.concatenate(errors) if errors else np.zeros(1)
    total = sum(len(j) for a in motions.values() for j in a.values())
    return PreparedFiles(p3, p2, {"mean_px": float(e.mean()),
                                  "median_px": float(np.median(e)),
                                  "p99_px": float(np.percentile(e, 99)),
                                  "frames_kept": kept, "frames_of_motions": total})
