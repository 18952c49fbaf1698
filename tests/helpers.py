"""Test helpers shared by several test files: slow obvious oracles and small fixtures' makers."""

from __future__ import annotations

import dataclasses
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest
import torch

from mocap_pipeline.body.model import BodyModel
from mocap_pipeline.body.reference import build_smplx_module, pose_kwargs, shape_components
from mocap_pipeline.errors import BodyModelError


def reference_joints(body_model: BodyModel, regressor, poses: np.ndarray, betas: np.ndarray,
                     trans: np.ndarray | None = None, dmpls: np.ndarray | None = None,
                     dtype: str = "float64", expression: np.ndarray | None = None,
                     v_template: np.ndarray | None = None) -> np.ndarray:
    """The slow, obvious path: smplx's full forward pass, then vertices @ W.T plus the
    skeleton mixture. regressor: a (J, V) array, or anything with ``vertex_weights``
    (J, V) and optional ``kinematic_weights`` (J, K). Returns (T, J, 3) metres."""
    verts, skel = smplx_forward(body_model, poses, betas, trans, dmpls, dtype=dtype,
                                expression=expression, v_template=v_template)
    vw = regressor if isinstance(regressor, np.ndarray) else regressor.vertex_weights
    out = np.einsum("jv,tva->tja", np.asarray(vw, np.float64), verts)
    kw = getattr(regressor, "kinematic_weights", None)
    if kw is not None:
        out = out + np.einsum("jk,tka->tja", np.asarray(kw, np.float64), skel)
    return out


def smplx_forward(model: BodyModel, poses: np.ndarray, betas: np.ndarray,
                  trans: np.ndarray | None = None, dmpls: np.ndarray | None = None,
                  batch_size: int = 256, dtype: str = "float64",
                  expression: np.ndarray | None = None,
                  v_template: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The slow, obvious forward pass: the full mesh through the smplx package's modules.

    poses: (T, 3K) axis-angle in kinematic order; betas: (B,) or (T, B), B <= S;
    trans: (T, 3) metres or None; dmpls: (T, D) or None (needs a DMPL file);
    expression: (T, E) SMPL-X expression coefficients or None; v_template: (V, 3) a
    subject template replacing the model's, or None.
    Returns vertices (T, V, 3) and kinematic joints (T, K, 3), metres, with `trans`
    added, in the frame the root rotation maps to (z-up for AMASS data).
    """
    if v_template is not None:
        model = dataclasses.replace(model, v_template=np.asarray(v_template, dtype=np.float64))
    tdtype = getattr(torch, dtype)
    poses = np.asarray(poses, dtype=np.float64)
    t = poses.shape[0]
    if poses.shape[1] != 3 * model.num_joints:
        raise BodyModelError(f"{model.path}: poses have {poses.shape[1]} values per frame, "
                             f"a {model.model_type} model needs {3 * model.num_joints}")
    coeffs = shape_components(model, betas, dmpls, t)
    trans = np.zeros((t, 3)) if trans is None else np.asarray(trans, dtype=np.float64)
    module = build_smplx_module(model, tdtype)
    if expression is not None and model.exprdirs is None:
        raise BodyModelError(f"{model.path}: expression given but the model file has no "
                             "expression blend shapes")

    def expr(sl):
        if expression is None:
            return None
        e = np.zeros((sl.stop - sl.start, model.exprdirs.shape[2]))
        part = np.asarray(expression, dtype=np.float64)[sl, : e.shape[1]]
        e[:, : part.shape[1]] = part
        return torch.as_tensor(e, dtype=tdtype)

    verts, joints = [], []
    with torch.no_grad():
        for s in range(0, t, batch_size):
            sl = slice(s, min(t, s + batch_size))
            pose = torch.as_tensor(poses[sl], dtype=tdtype)
            out = module(betas=torch.as_tensor(coeffs[sl], dtype=tdtype),
                         transl=torch.as_tensor(trans[sl], dtype=tdtype),
                         return_verts=True, **pose_kwargs(model, pose, expr(sl)))
            verts.append(out.vertices.numpy())
            joints.append(out.joints[:, : model.num_joints].numpy())
    return np.concatenate(verts), np.concatenate(joints)


def copy_padded_frames(grid: list[int], num_frames: int) -> list[int]:
    """The source frame of each output-grid frame `grid` of a window, as the authors pad
    (``padding_type="copy"``), written as a loop: grid frames before the clip take its
    first grid frame inside the clip, those after it the last one."""
    inside = [g for g in grid if 0 <= g < num_frames]
    return [inside[0] if g < 0 else inside[-1] if g >= num_frames else g for g in grid]


#: Debian's Chromium (``apt-get install chromium``), which renders the HTML pages in tests
CHROMIUM = Path("/usr/bin/chromium")
#: set (to 1) where a missing browser must fail the page tests instead of skipping them:
#: ``.ci/run`` installs Chromium and sets it
REQUIRE_BROWSER = "MOCAP_PIPELINE_REQUIRE_BROWSER"


def chromium_or_skip() -> None:
    """Skip the calling test without /usr/bin/chromium, or fail it where the environment
    variable REQUIRE_BROWSER says the browser must be there (CI)."""
    if CHROMIUM.exists():
        return
    message = (f"no {CHROMIUM} (Debian's `apt-get install chromium`): the page is not "
               "rendered")
    if os.environ.get(REQUIRE_BROWSER, "") not in ("", "0"):
        pytest.fail(f"{message}, and {REQUIRE_BROWSER} is set")
    pytest.skip(message)


def run_chromium(args: list[str], tmp_path: Path) -> subprocess.CompletedProcess:
    """Headless Chromium with `args` (e.g. ``--screenshot=FILE URL``), a fresh profile in
    `tmp_path`, no network services."""
    return subprocess.run(
        [str(CHROMIUM), "--headless", "--no-sandbox", "--disable-gpu",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--no-first-run", f"--user-data-dir={tmp_path / 'profile'}", *args],
        capture_output=True, text=True, timeout=180)


#: a model of a few thousand parameters: training tests run in seconds
TINY = dict(d_joint=8, d_temp=16, spatial_blocks=1, temporal_blocks=1, heads=2, drop_path=0.0)


def tiny_config(**kw):
    """A TrainConfig of the tiny model on 9-frame windows (``kw`` override its keys)."""
    from uplift.model import ModelConfig
    from uplift.recipe import TrainConfig

    base = dict(frames=9, out_stride=2, in_strides=(2, 4), batch_size=16, steps_per_epoch=4,
                epochs=2, lr=1e-3, weight_decay=1e-4, centre_stride=5, val_centre_stride=16,
                device="cpu", model=ModelConfig(**TINY))
    base.update(kw)
    return TrainConfig(**base)



#: a person standing upright facing the camera, camera frame (x right, y down, z forward),
#: metres from the pelvis, by joint name (of the shipped h36m17 and mpi_inf_3dhp17 sets);
#: the subject's right side is the image's left. Thighs and shanks 0.42 m, upper arms
#: 0.28 m, forearms 0.24 m: a body of human proportions.
STANDING_M = {
    "pelvis": (0.0, 0.0, 0.0), "spine": (0.0, -0.25, 0.0), "thorax": (0.0, -0.50, 0.0),
    "neck": (0.0, -0.55, 0.0), "neck_nose": (0.0, -0.62, -0.08), "head": (0.0, -0.70, 0.0),
    "head_top": (0.0, -0.82, 0.0),
    **{f"{side}_{joint}": (sign * x, y, 0.0)
       for side, sign in (("right", -1.0), ("left", 1.0))
       for joint, x, y in (("shoulder", 0.18, -0.52), ("elbow", 0.20, -0.24),
                           ("wrist", 0.22, 0.0), ("hip", 0.10, 0.02), ("knee", 0.11, 0.44),
                           ("ankle", 0.12, 0.86))},
}


def standing_body_mm(rng: np.random.Generator, frames: int,
                     names: str = "mpi_inf_3dhp17") -> np.ndarray:
    """(frames, J, 3) millimetres, camera frame: ``STANDING_M`` in the order of the joint
    set `names`, drifting slowly (a 2 mm random step per frame) with 3 mm of noise on each
    joint: random, yet a body that validate's plausibility checks accept (bones of human
    length, constant, a walking pace)."""
    from mocap_pipeline.regressors import load_joint_set

    pose = np.array([STANDING_M[n] for n in load_joint_set(names).names]) * 1000
    drift = np.cumsum(rng.normal(0.0, 2.0, (frames, 1, 3)), axis=0)
    return pose + drift + rng.normal(0.0, 3.0, (frames, len(pose), 3))


def h36m_world_body(rng: np.random.Generator) -> np.ndarray:
    """(32, 3) metres, world frame (z up): the 32 joints of a Human3.6M release pose,
    random feet-to-head, with the 17 a corpus keeps (``KEPT_JOINTS``) a standing body
    (``standing_body_mm``; validate checks bones' lengths). The camera frame's
    (x, y down, z) is the world's (x, -z, y) here."""
    from mocap_pipeline.sources.h36m import KEPT_JOINTS

    body = rng.normal(0, 0.12, (32, 3)) + [0.0, 0.35, 0.0]
    body[:, 2] = np.linspace(0.1, 1.7, 32)  # feet to head
    kept = standing_body_mm(rng, 1, "h36m17")[0] / 1000
    body[KEPT_JOINTS] = kept[:, [0, 2, 1]] * [1.0, 1.0, -1.0] + [0.0, 0.35, 0.95]
    return body


def write_prepared_h36m(root: Path, positions: dict) -> Path:
    """The corpus ``mocap-pipeline h36m`` makes (``root/corpus``) from prepared files it
    writes in `root`: ``data_3d_h36m.npz`` of `positions` ({subject: {action: (T, 32, 3)
    m world}}) and ``data_2d.npz``, their 17 kept joints projected by the Human3.6M rig's
    cameras of each subject, lens included."""
    import warnings

    from mocap_pipeline.cameras import load_rig
    from mocap_pipeline.cli import main
    from mocap_pipeline.sources.h36m import KEPT_JOINTS

    np.savez(root / "data_3d_h36m.npz", positions_3d=np.array(positions, dtype=object))
    rig = load_rig("h36m")
    det = {s: {a: [c.project_world(p[:, KEPT_JOINTS].astype(np.float64))
                   for c in rig.cameras if c.name.startswith(s + "/")]
               for a, p in acts.items()} for s, acts in positions.items()}
    np.savez(root / "data_2d.npz", positions_2d=np.array(det, dtype=object),
             metadata=np.array({"layout_name": "h36m", "num_joints": 17}, dtype=object))
    out = root / "corpus"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert main(["h36m", "--data-3d", str(root / "data_3d_h36m.npz"), "--data-2d",
                     str(root / "data_2d.npz"), "--output", str(out)]) == 0
    return out


def tiny_train_args(corpus, out, *extra) -> list[str]:
    """``uplift train`` arguments of a tiny h36m_81 run (N = 9, 2 epochs of 4 steps,
    batch 16, validating on split val) on `corpus` into `out`, then `extra`."""
    sets = ["frames=9", "out_stride=2", "in_strides=[4, 8]", "steps_per_epoch=4",
            "centre_stride=5", "val_centre_stride=16", "model.d_joint=8", "model.d_temp=16",
            "model.spatial_blocks=1", "model.temporal_blocks=1", "model.heads=2",
            "model.drop_path=0.0"]
    args = ["train", "--config", "h36m_81", "--corpus", str(corpus), "--out", str(out),
            "--epochs", "2", "--batch-size", "16", "--device", "cpu", "--val-split", "val",
            "--no-progress"]
    for s in sets:
        args += ["--set", s]
    return args + list(extra)

