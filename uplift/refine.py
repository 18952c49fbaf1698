"""The 3D pose refinement of Cai et al. (ICCV'19) as the Strided Transformer (Li et al.,
TMM'22) trains it: a second stage after the uplifting model, the paper's (*) rows.

The authors' configs name it (``USE_REFINE``, ``REFINE_FC_SIZE`` 1024,
``REFINE_DROP_RATE`` 0.5) but their code does not implement it; this module follows the
published design. For the centre frame of a window:

1. The 2D of the centre, from the key-frame input only: the centre's own 2D when it is
   a key-frame, else linear in time between the nearest key-frames of the window on
   either side (one side only: that key-frame's 2D). So it reads no 2D pose the model
   does not read (at s_in = s_out, the paper's (*) rows, every centre is a key-frame).
2. Lifted: those pixels back-projected through the pinhole intrinsics at the depths
   ``Z_j = Z_root + z_j`` (z_j the predicted root-relative depth): ``X_j = (u_j - cx)
   Z_j / fx``, ``Y_j = (v_j - cy) Z_j / fy``, made root-relative.
3. Refined: weights ``w = sigmoid(FC(ReLU-dropout(FC([predicted, lifted]))))`` (6 J ->
   ``fc_size`` -> 2 J) blend x and y, ``w * predicted + (1 - w) * lifted``; z stays the
   prediction's.

What it reads besides the model's input, so that scores are compared fairly (the
evaluate report and ``Refiner.describe`` say it):

- the camera intrinsics fx, fy, cx, cy of every view (pixels; lens distortion, the
  corpus's ``camera_k`` / ``camera_p``, is not undone, as in Li et al.);
- the absolute depth of the root joint at the centre frame: with ``root_depth: gt`` (Li
  et al.'s choice: their back-projection takes the ground-truth root) the ground truth;
  with ``fit`` none: the root position that best fits the predicted pose to the 2D
  through the intrinsics, by linear least squares (``fit_root_depth``).

Training (``TrainConfig.refine``; ``uplift refine``): the uplifting model is frozen (its
weights, eval mode) and only the refiner learns, on the model's plain centre output of
every training window, with the loss of the refined centre: the mean Euclidean joint
error against the root-relative ground truth. (Li et al. fine-tune both at lr 1e-5; here
the scores with and without refinement come from the same uplifting weights.) A mirrored
training row is the image mirror of its view, which is the view of a camera with
principal point ``w - cx`` (x -> -x about the image's centre column). Data-parallel
training works as for the model (the refiner's gradients are reduced). At evaluation the
flip-averaged centre prediction is refined with the unmirrored 2D and camera.

Checkpoints of a refinement run hold the frozen model as ``model`` and the refiner as
``refine`` (its state) and ``refine_config`` (``RefineConfig``).
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from mocap_pipeline.cameras import denormalize_pixels
from mocap_pipeline.errors import ConfigError
from mocap_pipeline.loader import WindowSpec

from .checkpoint import read_checkpoint
from .evaluate import EvalSequence, window_inputs
from .model import MODEL_RANGES, UpliftUpsample, num_parameters
from .ranges import Range, check_numbers
from .recipe import REFINE_ROOT_DEPTHS as ROOT_DEPTHS
from .recipe import TRAIN_RANGES, TrainConfig

#: the fewest metres a back-projection depth may be (a fitted depth can be nonsense)
_MIN_DEPTH_M = 1e-3


#: the allowed numbers of a saved RefineConfig (the recipe's keys where it has them)
_RANGES = {"num_joints": MODEL_RANGES["num_joints"],
           "root": Range(0, 999, "index of the root joint"),
           "fc_size": TRAIN_RANGES["refine_fc_size"],
           "drop_rate": TRAIN_RANGES["refine_drop_rate"]}


@dataclass
class RefineConfig:
    """The refiner's shape and inputs: J joints with root joint `root`, hidden FC width
    ``fc_size``, dropout ``drop_rate`` after the ReLU, the root depth source
    ``root_depth`` (``ROOT_DEPTHS``)."""

    num_joints: int
    root: int
    fc_size: int = 1024
    drop_rate: float = 0.5
    root_depth: str = "gt"

    def check(self, where: str = "config") -> None:
        check_numbers(self, _RANGES, where, "refine_config.")
        if not self.root < self.num_joints:
            raise ConfigError(f"{where}: refine_config: {self.num_joints} joints with root "
                              f"{self.root}")
        if self.root_depth not in ROOT_DEPTHS:
            raise ConfigError(f"{where}: refine_root_depth: one of {', '.join(ROOT_DEPTHS)}, "
                              f"got {self.root_depth!r}")


# ------------------------------------------------------------------ geometry


def centre_2d(pose_2d: torch.Tensor, keyframe_mask: torch.Tensor) -> torch.Tensor:
    """The 2D of each window's centre token from its key-frames (step 1 of the module
    docstring): (B, J, 2) normalised 2D.

    Parameters
    ----------
    pose_2d : tensor (B, M, J, 2), normalised 2D, zero at non-key-frames
    keyframe_mask : bool tensor (B, M), True at key-frames (a window without any gets
        its centre token's 2D, zero)
    """
    b, m = keyframe_mask.shape
    c = m // 2
    idx = torch.arange(m, device=keyframe_mask.device)
    left = torch.where(keyframe_mask & (idx <= c), idx, -1).amax(1)
    right = torch.where(keyframe_mask & (idx >= c), idx, m).amin(1)
    none = (left < 0) & (right >= m)
    left, right = torch.where(none, c, left), torch.where(none, c, right)
    left, right = torch.where(left < 0, right, left), torch.where(right >= m, left, right)
    span = (right - left).clamp_min(1).to(pose_2d.dtype)
    w = ((c - left).to(pose_2d.dtype) / span)[:, None, None]
    rows = torch.arange(b, device=pose_2d.device)
    return pose_2d[rows, left] * (1 - w) + pose_2d[rows, right] * w


def principal_points(camera: torch.Tensor, mirrored: torch.Tensor | None) -> torch.Tensor:
    """(B, 2) px principal points of the views as the rows show them: (cx, cy), or
    (w - cx, cy) for an image-mirrored row.

    Parameters
    ----------
    camera : tensor (B, 6), fx, fy, cx, cy, width, height (px)
    mirrored : bool tensor (B,) or None (no row mirrored)
    """
    c = camera[:, 2:4]
    if mirrored is None:
        return c
    cx = torch.where(mirrored.to(torch.bool), camera[:, 4] - camera[:, 2], camera[:, 2])
    return torch.stack([cx, camera[:, 3]], -1)


def lift_centre(pose_rel: torch.Tensor, pixels_px: torch.Tensor, root_depth_m: torch.Tensor,
                focal_px: torch.Tensor, principal_px: torch.Tensor, root: int) -> torch.Tensor:
    """The 2D back-projected at the predicted depths (step 2): (B, J, 3) root-relative m.

    Parameters
    ----------
    pose_rel : tensor (B, J, 3), m, the root-relative prediction (its z: depths)
    pixels_px : tensor (B, J, 2), px, the centre's 2D
    root_depth_m : tensor (B,), m, the root's absolute depth
    focal_px, principal_px : tensors (B, 2), px, (fx, fy) and (cx, cy)
    root : int, the root joint
    """
    z = (root_depth_m[:, None] + pose_rel[..., 2]).clamp_min(_MIN_DEPTH_M)
    xy = (pixels_px - principal_px[:, None]) * z[..., None] / focal_px[:, None]
    xyz = torch.cat([xy, z[..., None]], -1)
    return xyz - xyz[:, root:root + 1]


def fit_root_depth(pose_rel: torch.Tensor, pixels_px: torch.Tensor, focal_px: torch.Tensor,
                   principal_px: torch.Tensor) -> torch.Tensor:
    """(B,) m: the depth of the root position T that best fits the predicted pose to the
    2D: the linear least squares of the pinhole equations ``x_j (z_j + T_z) = X_j + T_x``,
    ``y_j (z_j + T_z) = Y_j + T_y`` (x_j = (u_j - cx) / fx, y_j = (v_j - cy) / fy) over
    all joints; exact for an exact pose. No ground truth is read.

    Parameters
    ----------
    pose_rel : tensor (B, J, 3), m, the root-relative prediction
    pixels_px : tensor (B, J, 2), px, the centre's 2D
    focal_px, principal_px : tensors (B, 2), px, (fx, fy) and (cx, cy)
    """
    b, j, _ = pose_rel.shape
    p = pose_rel.double()
    ray = (pixels_px.double() - principal_px.double()[:, None]) / focal_px.double()[:, None]
    a = torch.zeros(b, j, 2, 3, dtype=torch.float64, device=p.device)
    a[..., 0, 0] = a[..., 1, 1] = 1.0
    a[..., 2] = -ray
    rhs = ray * p[..., 2:] - p[..., :2]                        # (B, J, 2)
    a, rhs = a.reshape(b, 2 * j, 3), rhs.reshape(b, 2 * j, 1)
    at = a.transpose(1, 2)
    ridge = 1e-12 * torch.eye(3, dtype=torch.float64, device=p.device)  # all 2D in one point
    t = torch.linalg.solve(at @ a + ridge, at @ rhs)[:, :, 0]
    return t[:, 2].to(pose_rel.dtype)


# ------------------------------------------------------------------ the module


class Refiner(nn.Module):
    """The refinement stage (module docstring): ``refine`` takes a centre prediction and
    the window's input, ``forward`` the prediction and its lifted 2D."""

    def __init__(self, cfg: RefineConfig) -> None:
        super().__init__()
        cfg.check()
        self.cfg = cfg
        j = cfg.num_joints
        self.fc = nn.Sequential(nn.Linear(6 * j, cfg.fc_size), nn.ReLU(),
                                nn.Dropout(cfg.drop_rate), nn.Linear(cfg.fc_size, 2 * j),
                                nn.Sigmoid())

    def forward(self, pose_rel: torch.Tensor, lifted: torch.Tensor) -> torch.Tensor:
        """(B, J, 3) root-relative m: x and y blended, ``w pose_rel + (1 - w) lifted``; z
        of `pose_rel` (both (B, J, 3) root-relative m)."""
        b, j, _ = pose_rel.shape
        w = self.fc(torch.cat([pose_rel, lifted], -1).reshape(b, 6 * j)).reshape(b, j, 2)
        xy = w * pose_rel[..., :2] + (1 - w) * lifted[..., :2]
        return torch.cat([xy, pose_rel[..., 2:]], -1)

    def refine(self, centre: torch.Tensor, pose_2d: torch.Tensor,
               keyframe_mask: torch.Tensor, camera: torch.Tensor,
               root_depth_m: torch.Tensor | None = None,
               mirrored: torch.Tensor | None = None) -> torch.Tensor:
        """The refined centre pose (B, J, 3), root-relative m; a window without key-frames
        (no 2D to lift) keeps the prediction.

        Parameters
        ----------
        centre : tensor (B, J, 3), m, the model's centre prediction (any root offset)
        pose_2d : tensor (B, M, J, 2), normalised 2D input; keyframe_mask : bool (B, M)
        camera : tensor (B, 6), fx, fy, cx, cy, width, height (px) of each row's view
        root_depth_m : tensor (B,), m, the ground-truth root depth at the centre (needed
            with ``root_depth: gt``, ignored with ``fit``)
        mirrored : bool tensor (B,): rows whose image is mirrored (training), or None
        """
        camera = camera.to(centre.dtype)
        rel = centre - centre[:, self.cfg.root:self.cfg.root + 1]
        w, h = camera[:, 4:5], camera[:, 5:6]
        pixels = denormalize_pixels(centre_2d(pose_2d, keyframe_mask).to(centre.dtype), w, h)
        focal, principal = camera[:, 0:2], principal_points(camera, mirrored)
        if self.cfg.root_depth == "fit":
            depth = fit_root_depth(rel, pixels, focal, principal)
        elif root_depth_m is None:
            raise ValueError("root_depth gt: the refinement needs the ground-truth root depth")
        else:
            depth = root_depth_m.to(centre.dtype)
        lifted = lift_centre(rel, pixels, depth, focal, principal, self.cfg.root)
        return torch.where(keyframe_mask.any(1)[:, None, None], self(rel, lifted), rel)

    def describe(self) -> str:
        """What the refined scores used, for reports."""
        depth = ("the ground-truth root depth of each centre frame (as Li et al.)"
                 if self.cfg.root_depth == "gt" else
                 "no ground truth (the root depth fitted to the 2D and the prediction)")
        return (f"the 3D pose refinement of Cai et al. ICCV'19 as Li et al. TMM'22 train it "
                f"(FC {self.cfg.fc_size}, dropout {self.cfg.drop_rate:g}, "
                f"{num_parameters(self):,} parameters); it reads the camera intrinsics fx, fy, "
                f"cx, cy (no lens distortion) and {depth}")


class RefinedUplift(nn.Module):
    """The frozen uplifting model followed by the refiner, as a refinement run trains
    it: ``forward`` gives the refined plain centre output (B, J, 3); ``train()`` leaves
    the model in eval mode (no drop path) and only the refiner's parameters learn."""

    def __init__(self, model: UpliftUpsample, refiner: Refiner) -> None:
        super().__init__()
        self.model, self.refiner = model, refiner
        model.requires_grad_(False)
        model.eval()

    def train(self, mode: bool = True) -> RefinedUplift:
        self.training = mode
        self.refiner.train(mode)
        self.model.eval()
        return self

    def forward(self, pose_2d: torch.Tensor, keyframe_mask: torch.Tensor,
                camera: torch.Tensor, root_depth_m: torch.Tensor | None = None,
                mirrored: torch.Tensor | None = None) -> torch.Tensor:
        with torch.no_grad():
            _, centre = self.model(pose_2d, keyframe_mask)
        return self.refiner.refine(centre.float(), pose_2d, keyframe_mask, camera,
                                   root_depth_m, mirrored)


def refine_loss(module: nn.Module, batch: dict[str, torch.Tensor], *, root: int,
                amp_dtype: torch.dtype | None = None) -> torch.Tensor:
    """The loss of a refinement step: the mean Euclidean joint error (m) of the refined
    centre against the root-relative ground truth (0-d, with gradients).

    Parameters
    ----------
    module : a RefinedUplift, or a data-parallel wrapper of one
    batch : a step batch: ``pose_2d`` (B, M, J, 2), ``keyframe_mask`` (B, M), ``pose_3d``
        (B, M, J, 3) m, ``root_3d`` (B, M, 3) m, ``camera`` (B, 6) px, ``mirrored`` (B,)
    root : int, the root joint; amp_dtype : autocast dtype or None (float32)
    """
    device = next(p for p in module.parameters() if p.requires_grad).device
    get = {k: batch[k].to(device, non_blocking=True)
           for k in ("pose_2d", "keyframe_mask", "pose_3d", "root_3d", "camera", "mirrored")}
    c = get["pose_3d"].shape[1] // 2
    with torch.autocast(device.type, dtype=amp_dtype, enabled=amp_dtype is not None):
        refined = module(get["pose_2d"], get["keyframe_mask"], get["camera"],
                         get["root_3d"][:, c, 2], get["mirrored"])
    target = get["pose_3d"][:, c] - get["pose_3d"][:, c, root:root + 1]
    return (refined.float() - target).norm(dim=-1).mean()


# ------------------------------------------------------------------ runs and checkpoints


def refine_stage(model: UpliftUpsample, cfg: TrainConfig, root: int, init: str | Path | None,
                 resuming: bool) -> RefinedUplift:
    """The module a refinement run trains: `model` (the ``init`` checkpoint's weights)
    frozen, and a new refiner of the recipe's ``refine_*`` keys. ConfigError when there
    is no trained model to refine (a new run without `init`).

    Parameters
    ----------
    model : UpliftUpsample, the trained model (built from `init`, or restored on resume)
    cfg : TrainConfig with ``refine: true``; root : int, the corpus's root joint
    init : the checkpoint the run refines (None on resume); resuming : a resumed run
    """
    if init is None and not resuming:
        raise ConfigError("refine: true trains the refinement of a trained model: give its "
                          "checkpoint (uplift refine --checkpoint RUN, or uplift train --init "
                          "FILE)")
    rcfg = RefineConfig(model.cfg.num_joints, root, cfg.refine_fc_size, cfg.refine_drop_rate,
                        cfg.refine_root_depth)
    return RefinedUplift(model, Refiner(rcfg).to(next(model.parameters()).device))


def refine_entries(refined: RefinedUplift | None) -> dict[str, Any]:
    """The checkpoint entries of a refinement run's refiner (none without one)."""
    if refined is None:
        return {}
    return {"refine": copy.deepcopy(refined.refiner.state_dict()),
            "refine_config": asdict(refined.refiner.cfg)}


def refiner_of(content: dict[str, Any], where: str, num_joints: int,
               device: str | torch.device = "cpu") -> Refiner | None:
    """The refiner a checkpoint's content holds, in eval mode (None when it holds none);
    ConfigError naming `where` and the key when ``refine_config`` or ``refine`` is damaged
    or does not fit the model.

    Parameters
    ----------
    content : dict, a checkpoint file's content (``read_checkpoint``)
    where : str, the file, for messages
    num_joints : int, the joints of the checkpoint's model
    device : where the refiner goes
    """
    data = content.get("refine_config")
    if data is None and content.get("refine") is None:
        return None
    known = [f.name for f in fields(RefineConfig)]
    if not isinstance(data, dict) or set(data) - set(known) or "num_joints" not in data:
        raise ConfigError(f"{where}: key refine_config: not a mapping of {', '.join(known)}; "
                          "the file is damaged or edited")
    try:
        cfg = RefineConfig(**data)
        cfg.check(where)
    except TypeError as error:
        raise ConfigError(f"{where}: key refine_config: {error}") from None
    if cfg.num_joints != num_joints:
        raise ConfigError(f"{where}: key refine_config: {cfg.num_joints} joints, the model "
                          f"{num_joints}")
    refiner = Refiner(cfg)
    state = content.get("refine")
    shapes = {k: tuple(v.shape) for k, v in refiner.state_dict().items()}
    if not isinstance(state, dict) or {k: tuple(getattr(v, "shape", ())) for k, v in
                                       state.items()} != shapes:
        raise ConfigError(f"{where}: key refine: not the weights of its refine_config; the "
                          "file is damaged or edited")
    if not all(torch.isfinite(v).all() for v in state.values()):
        raise ConfigError(f"{where}: key refine: holds NaN or infinite values; take an "
                          "earlier checkpoint")
    refiner.load_state_dict(state)
    return refiner.to(device).eval()


def restore_refiner(refined: RefinedUplift, saved: dict[str, Any], where: str) -> None:
    """The refiner weights of a refinement run's ``checkpoint.pt`` (read to resume) into
    `refined`; ConfigError when the file holds none or damaged ones."""
    refiner = refiner_of(saved, where, refined.refiner.cfg.num_joints)
    if refiner is None or refiner.cfg != refined.refiner.cfg:
        raise ConfigError(f"{where}: key refine: no refiner of this run's refine_* keys; "
                          "the run cannot be continued")
    refined.refiner.load_state_dict(refiner.state_dict())


def load_refiner(path: str | Path, num_joints: int, device: str | torch.device = "cpu"
                 ) -> Refiner | None:
    """The refiner saved in checkpoint file `path` (None: it holds none), in eval mode on
    `device`; `num_joints`: those of the file's model (``refiner_of``)."""
    return refiner_of(read_checkpoint(path), str(path), num_joints, device)


# ------------------------------------------------------------------ evaluation


#: windows refined at once in evaluation (bounds the memory of their inputs)
_CHUNK = 1024


def job_refinement(refiner: Refiner, spec: WindowSpec
                   ) -> Callable[[EvalSequence, Any, np.ndarray], np.ndarray]:
    """``post(seq, job, pred)`` for ``uplift.evaluate.predict_jobs``: the centre
    predictions (K, J, 3) of one job's windows refined, float64, root-relative m. The
    refiner reads the job's window inputs, the clip's camera (``EvalSequence.camera``)
    and, with ``root_depth: gt``, the clip's ground-truth root depth at each centre
    (``EvalSequence.pose_3d``, camera frame); ConfigError when the clip lacks them.

    Parameters
    ----------
    refiner : Refiner, on the device it runs on (run in eval mode, then set back: a
        training run validates with it)
    spec : WindowSpec of the model's windows
    """
    device = next(refiner.parameters()).device
    root = refiner.cfg.root

    def post(seq: EvalSequence, job: Any, pred: np.ndarray) -> np.ndarray:
        if seq.camera is None:
            raise ConfigError(f"{seq.name or 'a sequence'}: no camera intrinsics, which the "
                              "refinement reads; evaluate a corpus, or use --no-refine")
        out = []
        for a in range(0, len(job.centres), _CHUNK):
            part = slice(a, a + _CHUNK)
            p2, mask = window_inputs(seq, job.centres[part], job.in_strides[part], spec,
                                     job.align, job.keyframes)
            k = len(p2)
            camera = torch.as_tensor(np.asarray(seq.camera, np.float32)).expand(k, 6)
            depth = torch.as_tensor(seq.pose_3d[job.centres[part], root, 2], dtype=torch.float32)
            if refiner.cfg.root_depth == "gt" and not bool((depth > 0).all()):
                raise ConfigError(f"{seq.name or 'a sequence'}: no ground-truth root depth "
                                  "(its 3D is not in the camera frame), which this "
                                  "refinement (root_depth gt) reads; use --no-refine")
            training, _ = refiner.training, refiner.eval()
            with torch.no_grad():
                refined = refiner.refine(torch.as_tensor(pred[part], dtype=torch.float32
                                                         ).to(device),
                                         torch.from_numpy(p2).to(device),
                                         torch.from_numpy(mask).to(device), camera.to(device),
                                         depth.to(device))
            refiner.train(training)
            out.append(refined.double().cpu().numpy())
        return np.concatenate(out) if out else pred
    return post
