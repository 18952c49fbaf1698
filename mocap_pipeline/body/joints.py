"""Exact regressed joints of the posed SMPL-family mesh, without building the mesh.

Linear blend skinning is linear in the rest vertices and a joint regressor R (J, V) is
linear in the posed vertices, so for every frame

    joint_j = sum_k  Rot_k (C_jk + D_jk f) + M_jk tsk_k        (+ trans * sum_v R_jv)

with ``Rot_k, tsk_k`` the skinning transform of bone k (forward kinematics with the rest
joint removed: ``tsk_k = t_k - Rot_k J_k``), ``f`` the pose-blend features (R_k - I),
``M = R W``, ``C_jk = sum_v R_jv W_vk v_shaped_v`` and ``D_jk = sum_v R_jv W_vk P_v``.
M, C, D are precomputed once per (body model, regressor), with the shape and DMPL parts
kept as linear maps of the coefficients, so a sequence costs only forward kinematics of
the bones on the used chains and one small matrix product per frame. Only (joint, bone)
pairs with M_jk != 0, pose features that reach them, and the bones on their chains are
kept. A regressor may also mix posed skeleton joints (``kinematic_weights`` (J, K)).

The result equals (smplx forward vertices) @ R.T to rounding (see tests).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from ..errors import BodyModelError
from ..records import Motion
from .model import BodyModel


@dataclass
class _Plan:
    """Index structure of the sparse evaluation (compact bone numbering)."""

    bones: np.ndarray         # (B,) model joint ids used, ancestors included, sorted
    parent_pos: np.ndarray    # (B,) position of each bone's parent in `bones` (-1 root)
    levels: list[np.ndarray]  # positions in `bones` grouped by tree depth (root first)
    rot_joints: np.ndarray    # (L,) model joint ids whose local rotation is needed
    pair_joint: np.ndarray    # (Q,) target joint of each (joint, bone) pair
    pair_bone: np.ndarray     # (Q,) position in `bones` of each pair's bone
    feat_cols: np.ndarray     # (F,) used pose-blend feature columns (of 9 (K - 1))
    kin_joint: np.ndarray     # (N,) target joint of each kinematic term
    kin_bone: np.ndarray      # (N,) position in `bones` of each kinematic term's joint


def _regressor_arrays(regressor, model: BodyModel) -> tuple[np.ndarray, np.ndarray | None]:
    if isinstance(regressor, np.ndarray):
        vw, kw = regressor, None
    else:
        vw, kw = regressor.vertex_weights, getattr(regressor, "kinematic_weights", None)
    vw = np.asarray(vw, dtype=np.float64)
    if vw.ndim != 2 or vw.shape[1] != model.num_vertices:
        raise BodyModelError(f"regressor has shape {vw.shape}; the {model.model_type} model "
                             f"{model.path} has {model.num_vertices} vertices")
    if kw is not None:
        kw = np.asarray(kw, dtype=np.float64)
        if kw.shape != (vw.shape[0], model.num_joints):
            raise BodyModelError(f"kinematic weights have shape {kw.shape}, expected "
                                 f"({vw.shape[0]}, {model.num_joints})")
        if not kw.any():
            kw = None
    return vw, kw


def _depths(parents: np.ndarray) -> np.ndarray:
    d = np.zeros(len(parents), dtype=np.int64)
    for k in range(1, len(parents)):
        d[k] = d[parents[k]] + 1
    return d


def _plan(model: BodyModel, m: np.ndarray, kw: np.ndarray | None,
          d_full: np.ndarray) -> _Plan:
    parents = model.parents
    pair_joint, pair_bone = np.nonzero(m)
    kin_joint, kin_bone = np.nonzero(kw) if kw is not None else (np.zeros(0, int),) * 2
    used = set(pair_bone.tolist()) | set(kin_bone.tolist())
    for k in list(used):  # forward kinematics needs every ancestor
        while parents[k] >= 0:
            k = int(parents[k])
            used.add(k)
    bones = np.array(sorted(used), dtype=np.int64)
    pos = {int(b): i for i, b in enumerate(bones)}
    parent_pos = np.array([pos.get(int(parents[b]), -1) for b in bones], dtype=np.int64)
    depth = _depths(parents)[bones]
    levels = [np.nonzero(depth == d)[0] for d in range(int(depth.max()) + 1)] if len(bones) \
        else []
    feat_cols = np.nonzero(np.abs(d_full).sum(axis=(0, 1)) > 0)[0]
    feat_joints = np.unique(feat_cols // 9 + 1)
    rot_joints = np.union1d(bones, feat_joints).astype(np.int64)
    return _Plan(bones, parent_pos, levels, rot_joints, pair_joint.astype(np.int64),
                 np.array([pos[int(b)] for b in pair_bone], dtype=np.int64), feat_cols,
                 kin_joint.astype(np.int64), np.array([pos[int(b)] for b in kin_bone],
                                                      dtype=np.int64))


@dataclass(frozen=True)
class ModelInfo:
    """What JointRegressor keeps of its body model."""

    path: str
    model_type: str
    num_joints: int
    num_betas: int
    template_shape: tuple[int, int]


class JointRegressor:
    """Fast exact target joints for one (body model, regressor) pair.

    regressor: a Regressor (fields ``vertex_weights`` (J, V), ``kinematic_weights``
    (J, K) or None) or a plain (J, V) array. dtype: torch.float32 (default) or float64.
    device: torch device ("cpu", "cuda").
    """

    def __init__(self, body_model: BodyModel, regressor, dtype: torch.dtype = torch.float32,
                 device: str | torch.device = "cpu", chunk_frames: int = 8192) -> None:
        # only the model's description is kept: its arrays (hundreds of MB for SMPL-X) are
        # not needed once the terms below are computed
        self.model = ModelInfo(body_model.path, body_model.model_type, body_model.num_joints,
                               body_model.num_betas, body_model.v_template.shape)
        self.dtype, self.device, self.chunk = dtype, torch.device(device), chunk_frames
        vw, kw = _regressor_arrays(regressor, body_model)
        support = np.nonzero(np.abs(vw).sum(axis=0) > 0)[0]  # vertices the regressor touches
        rv, w = vw[:, support], body_model.weights[support]
        m = rv @ w                                            # (J, K)
        j_idx, k_idx = np.nonzero(m)
        a = rv[j_idx] * w[:, k_idx].T                         # (Q, S): R_jv W_vk per pair
        d_full = np.einsum("qs,sap->qap", a, body_model.posedirs[support])
        self.plan = plan = _plan(body_model, m, kw, d_full)
        self.num_out = vw.shape[0]
        self.rowsum = vw.sum(axis=1) + (kw.sum(axis=1) if kw is not None else 0.0)  # (J,)
        self.pair_m = m[j_idx, k_idx]                         # (Q,)
        self.kin_w = kw[plan.kin_joint, plan.bones[plan.kin_bone]] \
            if kw is not None else np.zeros(0)
        # per-pair constants, shape part and per-frame part: C = c0 + cs @ betas + cd @ dyn,
        # dyn = [DMPLs | SMPL-X expression] coefficients of the frame
        self._a, self._support = a, support  # kept for per-subject templates
        self.c0 = a @ body_model.v_template[support]                        # (Q, 3)
        self.cs = np.einsum("qs,sab->qab", a, body_model.shapedirs[support])  # (Q, 3, S)
        self.d = d_full[:, :, plan.feat_cols]                                # (Q, 3, F)
        # skeleton of the used bones: J = j0 + js @ betas + jd @ dyn
        jr = self._jr = body_model.J_regressor[plan.bones]
        self.j0 = jr @ body_model.v_template
        self.js = np.einsum("bv,vas->bas", jr, body_model.shapedirs)
        dyn = [x for x in (body_model.dmpldirs, body_model.exprdirs) if x is not None]
        self.num_dmpls = body_model.num_dmpls
        self.num_expr = 0 if body_model.exprdirs is None else body_model.exprdirs.shape[2]
        if dyn:
            dyn_dirs = np.concatenate(dyn, axis=2)                           # (V, 3, D + E)
            self.cd = np.einsum("qs,sab->qab", a, dyn_dirs[support])
            self.jd = np.einsum("bv,vas->bas", jr, dyn_dirs)
        else:
            self.cd = self.jd = None
        self._t = self._tensors()

    @property
    def needed_joints(self) -> np.ndarray:
        """(L,) kinematic joints whose rotations the result depends on; the others may
        hold anything (e.g. zeros) without changing it."""
        return self.plan.rot_joints

    # ------------------------------------------------------------------ set-up

    def _tensors(self) -> dict[str, torch.Tensor]:
        p = self.plan

        def t(x, dtype=None):
            return torch.as_tensor(np.ascontiguousarray(x), dtype=dtype or self.dtype,
                                   device=self.device)

        q, f = self.d.shape[0], self.d.shape[2]
        out = {
            "d": t(self.d.reshape(q * 3, f)),                        # (Q*3, F)
            "feat_row": t(np.searchsorted(p.rot_joints, p.feat_cols // 9 + 1) * 9
                          + p.feat_cols % 9, torch.long),
            "feat_eye": t(np.eye(3).reshape(9)[p.feat_cols % 9]),
            "has_parent": t((p.parent_pos >= 0).astype(np.float64)),
            "pair_m": t(self.pair_m), "kin_w": t(self.kin_w),
            "pair_joint": t(p.pair_joint, torch.long), "pair_bone": t(p.pair_bone, torch.long),
            "kin_joint": t(p.kin_joint, torch.long), "kin_bone": t(p.kin_bone, torch.long),
            "rowsum": t(self.rowsum),
            "rot_pos_of_bone": t(np.searchsorted(p.rot_joints, p.bones), torch.long),
            "parent_pos": t(p.parent_pos, torch.long),
            "levels": [t(lv, torch.long) for lv in p.levels],
            "levels_parent": [t(p.parent_pos[lv], torch.long) for lv in p.levels],
        }
        return out

    def shape_terms(self, betas: np.ndarray, v_template: np.ndarray | None = None
                    ) -> tuple[np.ndarray, np.ndarray]:
        """Per-sequence constants from the betas: C (Q, 3) and bone rest joints (B, 3).
        v_template: (V, 3) a subject's own template replacing the model's (SMPL-X stageii
        files may carry one), or None."""
        b = np.asarray(betas, dtype=np.float64).reshape(-1)
        s = self.model.num_betas
        if b.shape[0] > s:
            if np.any(b[s:] != 0):
                raise BodyModelError(
                    f"{self.model.path}: motion has {b.shape[0]} betas but the model has only "
                    f"{s} shape components; use a model with all of them (AMASS: the "
                    "16-component SMPL+H download)")
            b = b[:s]
        c0, j0 = self.c0, self.j0
        if v_template is not None:
            v_template = np.asarray(v_template, dtype=np.float64)
            if v_template.shape != self.model.template_shape:
                raise BodyModelError(f"subject template has shape {v_template.shape}; the model "
                                     f"{self.model.path} needs {self.model.template_shape}")
            c0, j0 = self._a @ v_template[self._support], self._jr @ v_template
        return c0 + self.cs[:, :, : b.shape[0]] @ b, j0 + self.js[:, :, : b.shape[0]] @ b

    # ------------------------------------------------------------------ evaluation

    def joints(self, motion: Motion) -> np.ndarray:
        """Target joints (T, J, 3) of `motion`, world frame, metres, translation applied."""
        if motion.model_type != self.model.model_type:
            raise BodyModelError(f"{motion.relpath}: a {motion.model_type} motion cannot use the "
                                 f"{self.model.model_type} model {self.model.path}")
        dmpls = motion.dmpls if self.num_dmpls else None
        expression = motion.expression if self.num_expr else None  # no expression space: none
        return self.evaluate(motion.poses, motion.betas, motion.trans, dmpls, expression,
                             v_template=motion.v_template)

    def evaluate(self, poses: np.ndarray, betas: np.ndarray, trans: np.ndarray | None = None,
                 dmpls: np.ndarray | None = None, expression: np.ndarray | None = None,
                 v_template: np.ndarray | None = None) -> np.ndarray:
        """poses (T, 3K) axis-angle, betas (B,), trans (T, 3) metres, dmpls (T, D) or None,
        expression (T, E) SMPL-X expression coefficients or None, v_template (V, 3) a
        subject template replacing the model's, or None
        -> joints (T, J, 3) as a NumPy array of the evaluator's dtype."""
        poses = np.asarray(poses)
        t_frames = poses.shape[0]
        if poses.ndim != 2 or poses.shape[1] != 3 * self.model.num_joints:
            raise BodyModelError(f"poses have shape {poses.shape}; the {self.model.model_type} "
                                 f"model needs (T, {3 * self.model.num_joints})")
        c, jb = self.shape_terms(betas, v_template)
        dyn = self._dynamic(t_frames, dmpls, expression)
        out = []
        for s in range(0, t_frames, self.chunk):
            sl = slice(s, min(t_frames, s + self.chunk))
            out.append(self._chunk(poses[sl], c, jb, None if trans is None else trans[sl],
                                   None if dyn is None else dyn[sl]))
        res = torch.cat(out) if out else torch.zeros((0, self.num_out, 3), dtype=self.dtype)
        return res.cpu().numpy()

    def _dynamic(self, t_frames: int, dmpls, expression) -> np.ndarray | None:
        """(T, D + E) per-frame coefficients [DMPLs | expression], zero-filled; None if
        neither is given."""
        if dmpls is None and expression is None:
            return None
        if dmpls is not None and not self.num_dmpls:
            raise BodyModelError(f"{self.model.path}: DMPLs given but no DMPL file is attached")
        if expression is not None and not self.num_expr:
            raise BodyModelError(f"{self.model.path}: expression given but the model file has "
                                 "no expression blend shapes")
        out = np.zeros((t_frames, self.num_dmpls + self.num_expr))
        for part, start, size in ((dmpls, 0, self.num_dmpls),
                                  (expression, self.num_dmpls, self.num_expr)):
            if part is not None:
                part = np.asarray(part, dtype=np.float64)[:, :size]
                out[:, start:start + part.shape[1]] = part
        return out

    def _chunk(self, poses, c, jb, trans, dmpls) -> torch.Tensor:
        """(T, J, 3) joints of one chunk. Works frames-last, (items, rows, T), so every
        elementwise step runs over long contiguous frame vectors and gathers copy blocks."""
        tt, p = self._t, self.plan
        dev, dt = self.device, self.dtype
        n = poses.shape[0]
        aa = torch.as_tensor(np.ascontiguousarray(
            poses.reshape(n, -1, 3)[:, p.rot_joints].transpose(1, 2, 0)), dtype=dt, device=dev)
        rot = _rodrigues_cols(aa)                                   # (L, 9, T)
        q, b = len(p.pair_joint), len(p.bones)
        c_t = torch.as_tensor(c, dtype=dt, device=dev).reshape(q * 3, 1)   # (Q*3, 1)
        jb_t = torch.as_tensor(jb, dtype=dt, device=dev)[:, :, None]       # (B, 3, 1)
        if dmpls is not None:
            dm = torch.as_tensor(dmpls, dtype=dt, device=dev).T           # (D, T)
            d = dm.shape[0]
            cd = torch.as_tensor(self.cd[:, :, :d], dtype=dt, device=dev).reshape(q * 3, d)
            jd = torch.as_tensor(self.jd[:, :, :d], dtype=dt, device=dev).reshape(b * 3, d)
            c_t = c_t + cd @ dm
            jb_t = jb_t + (jd @ dm).reshape(b, 3, n)
        # pose-blend features f (F, T) and per-pair rest points u = C + D f  (Q, 3, T)
        feats = rot.reshape(-1, n).index_select(0, tt["feat_row"]) - tt["feat_eye"][:, None]
        u = (c_t + tt["d"] @ feats).reshape(q, 3, n)
        # forward kinematics over the used bones, level by level
        r_local = rot.index_select(0, tt["rot_pos_of_bone"])        # (B, 9, T)
        parent = tt["parent_pos"].clamp(min=0)
        rel = jb_t - jb_t.index_select(0, parent) * tt["has_parent"][:, None, None]
        rel = rel.expand(b, 3, n)
        r_world = torch.empty_like(r_local)
        t_world = torch.empty((b, 3, n), dtype=dt, device=dev)
        root = tt["levels"][0]
        r_world[root] = r_local[root]
        t_world[root] = rel[root]
        for lv, par in zip(tt["levels"][1:], tt["levels_parent"][1:], strict=True):
            rp = r_world.index_select(0, par)
            r_world[lv] = _matmul33(rp, r_local.index_select(0, lv))
            t_world[lv] = _matvec3(rp, rel.index_select(0, lv)) + t_world.index_select(0, par)
        t_skin = t_world - _matvec3(r_world, jb_t.expand(b, 3, n))  # (B, 3, T)
        # sum over (joint, bone) pairs, then kinematic mixtures
        pb = tt["pair_bone"]
        contrib = _matvec3(r_world.index_select(0, pb), u) + \
            tt["pair_m"][:, None, None] * t_skin.index_select(0, pb)
        out = torch.zeros((self.num_out, 3, n), dtype=dt, device=dev)
        out.index_add_(0, tt["pair_joint"], contrib)
        if len(p.kin_joint):
            out.index_add_(0, tt["kin_joint"], tt["kin_w"][:, None, None] *
                           t_world.index_select(0, tt["kin_bone"]))
        if trans is not None:
            tr = torch.as_tensor(np.ascontiguousarray(trans.T), dtype=dt, device=dev)
            out = out + tr[None] * tt["rowsum"][:, None, None]
        return out.permute(2, 0, 1)


def _matmul33(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Row-major 3x3 products of frames-last stacks: (N, 9, T) x (N, 9, T) -> (N, 9, T)."""
    n, t = a.shape[0], a.shape[2]
    return (a.reshape(n, 3, 3, 1, t) * b.reshape(n, 1, 3, 3, t)).sum(2).reshape(n, 9, t)


def _matvec3(a: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """(N, 9, T) row-major matrices times (N, 3, T) vectors -> (N, 3, T)."""
    n, t = a.shape[0], a.shape[2]
    return (a.reshape(n, 3, 3, t) * v.reshape(n, 1, 3, t)).sum(2)


def _rodrigues_cols(aa: torch.Tensor) -> torch.Tensor:
    """Frames-last Rodrigues: (L, 3, T) axis-angle -> (L, 9, T) row-major matrices."""
    x, y, z = aa[:, 0], aa[:, 1], aa[:, 2]
    theta2 = x * x + y * y + z * z
    small = theta2 < 1e-8
    theta = torch.sqrt(torch.where(small, torch.ones_like(theta2), theta2))
    # sin(t)/t and (1 - cos t)/t^2 with their Taylor series near 0
    a = torch.where(small, 1 - theta2 / 6, torch.sin(theta) / theta)
    b = torch.where(small, 0.5 - theta2 / 24, (1 - torch.cos(theta)) / (theta * theta))
    # R = I + a K + b K^2, K the cross-product matrix of (x, y, z)
    return torch.stack([
        1 - b * (y * y + z * z), b * x * y - a * z, b * x * z + a * y,
        b * x * y + a * z, 1 - b * (x * x + z * z), b * y * z - a * x,
        b * x * z - a * y, b * y * z + a * x, 1 - b * (x * x + y * y),
    ], 1)
