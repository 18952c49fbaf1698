"""The authors' evaluation protocol (their ``eval.py`` and ``common/dataset/action_wise_eval.py``)
and their validation during training, on corpora of mocap-pipeline.

Test protocol (``evaluate_sequences``), per key-frame stride s_in:

- Every frame index that is a multiple of s_out is a window centre; key-frames are the
  frames whose *global* frame index (clip start in its recording + index) is a multiple
  of s_in; only they carry 2D input.
- The prediction of a centre is the model's centre output, averaged with the un-mirrored
  centre output of the mirrored input (``flip``).
- Frames between two centres are linearly interpolated; frames after the last centre
  hold its prediction.
- Scores over all frames (``all_frames``) and over the key-frames only (``key_frames``):
  MPJPE, N-MPJPE, P-MPJPE in mm, frame-wise (mean over every frame of every clip) and, for
  Human3.6M, per action with AW = the mean of the action means.
- MPI-INF-3DHP (``protocol="3dhp"``): the model runs at ``model_fps`` (25 Hz); clips at a
  higher rate are sampled down (frames whose global index is a multiple of the factor),
  predicted and upsampled bilinearly back to every frame; PCK at 150 mm and AUC over
  ``AUC_THRESHOLDS_MATLAB`` (0:5:150 mm, the dataset's script) and ``AUC_THRESHOLDS_PAPER``
  (5:5:150 mm, the paper's text) on the script's 14 joints (head top, neck, shoulders,
  elbows, wrists, hips, knees, ankles), MPJPE on all joints, overall and per sequence.

Window edges as theirs: grid frames before the first / after the last frame of a clip
repeat the first / last frame *of the window's grid* (numpy ``edge`` padding of the
strided sequence), while the key-frame mask follows the unpadded frame indices: the same
rule as for training windows (one function, ``mocap_pipeline.loader.grid_frames``).

Validation during training (``ValidationSet``), as their train.py: a centre every
``centre_stride``-th frame (4 on Human3.6M, 8 on AMASS), key-frames aligned to the centre
(the centre is a key-frame), s_in drawn per window from the training strides by a fixed
seed (the same windows at every validation), the flip-averaged centre output scored.

All poses are root-relative in the corpus's camera frame; errors are reported in mm.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from mocap_pipeline.cameras import mirror_points, normalize_pixels
from mocap_pipeline.loader import Corpus, WindowSpec, grid_frames
from mocap_pipeline.shards import read_shard_data

from .distributed import SINGLE, Ranks
from .metrics import joint_errors, mpjpe, n_mpjpe, p_mpjpe
from .model import UpliftUpsample
from .report import _POSE_METRICS
from .scores import pck_scores, pose_errors, summarise

#: the 15 Human3.6M actions in the paper's table order (the authors' ``renamed_actions``)
#: names some copies of the dataset use for two of them
_ACTION_ALIASES = {"TakingPhoto": "Photo", "WalkingDog": "WalkDog"}
#: MPI-INF-3DHP test-set joints scored by PCK / AUC (its script's 8 joint groups)
MPI_PCK_JOINTS = ("head_top", "neck", "right_shoulder", "left_shoulder", "right_elbow",
                  "left_elbow", "right_wrist", "left_wrist", "right_hip", "left_hip",
                  "right_knee", "left_knee", "right_ankle", "left_ankle")
PROTOCOLS = ("auto", "h36m", "3dhp", "frames")


def action_of(sequence: str) -> str:
    """The Human3.6M action of a sequence name: ``"Walking 1"`` -> ``"Walking"``,
    ``"SittingDown 2"`` -> ``"SittingDown"``, ``"TakingPhoto"`` -> ``"Photo"`` (as the
    authors' ``action.split(' ')[0]``, also for ``.`` / ``_`` suffixes and digits)."""
    name = re.split(r"[ ._]", sequence.strip(), maxsplit=1)[0].rstrip("0123456789")
    return _ACTION_ALIASES.get(name, name)


# ------------------------------------------------------------------ sequences


@dataclass
class EvalSequence:
    """One clip to evaluate: ``pose_2d`` (T, J, 2) normalised 2D (``X / w * 2 - [1, h / w]``),
    ``pose_3d`` (T, J, 3) camera-frame metres; ``frame_start``: index of its first frame
    in the recording (key-frames align to it); ``fps`` its frame rate (Hz);
    ``image_size_px`` (width, height) of the image the 2D was normalised with, when
    known (previews draw the 2D in pixels); ``camera`` (6,) its view's fx, fy, cx, cy,
    width, height (px), when known (``uplift.refine`` reads them)."""

    pose_2d: np.ndarray
    pose_3d: np.ndarray
    name: str = ""
    subject: str = ""
    sequence: str = ""
    subset: str = ""
    frame_start: int = 0
    fps: float = 50.0
    image_size_px: tuple[float, float] | None = None
    camera: np.ndarray | None = None

    @property
    def action(self) -> str:
        return action_of(self.sequence)

    def __len__(self) -> int:
        return len(self.pose_2d)


@dataclass
class JointInfo:
    """What the protocol needs of a joint set: names, root index, flip permutation."""

    names: list[str]
    root: int
    flip_perm: list[int] = field(default_factory=list)

    @classmethod
    def of_corpus(cls, corpus: Corpus) -> JointInfo:
        return cls(list(corpus.joint_names), int(corpus.root),
                   [int(i) for i in corpus.flip_perm])


_META = ("clip_id", "subject", "sequence", "subset", "fps", "placement_frame_start")


def corpus_sequences(folder: str | Path, split: str | Sequence[str] | None
                     ) -> tuple[list[EvalSequence], JointInfo]:
    """Every clip of `split` of a corpus folder, in manifest order, with its metadata, and
    the corpus's joint set; 2D normalised with each clip's image size.

    Parameters
    ----------
    folder : str or Path, the corpus folder (``manifest.json``)
    split : a split name, several, or None (every split)
    """
    corpus = Corpus(folder, split)
    seqs = []
    for si, shard in enumerate(corpus.shards):
        meta = read_shard_data(shard.path, only=_META).columns
        arrays = corpus.shard_arrays(si)
        for clip in shard.clip_ids.tolist():
            lo, hi = int(arrays["offsets"][clip]), int(arrays["offsets"][clip + 1])
            w, h = arrays["camera"][clip, 4:6].tolist()
            p2d = normalize_pixels(arrays["joints_2d"][lo:hi], w, h)
            seqs.append(EvalSequence(
                pose_2d=p2d.astype(np.float32),
                pose_3d=np.asarray(arrays["joints_3d_camera"][lo:hi], np.float32),
                name=str(meta["clip_id"][clip]), subject=str(meta["subject"][clip]),
                sequence=str(meta["sequence"][clip]), subset=str(meta["subset"][clip]),
                frame_start=int(meta["placement_frame_start"][clip]),
                fps=float(meta["fps"][clip]), image_size_px=(float(w), float(h)),
                camera=np.asarray(arrays["camera"][clip], np.float64)))
    return seqs, JointInfo.of_corpus(corpus)


def detect_protocol(seqs: Sequence[EvalSequence]) -> str:
    """h36m when every clip is Human3.6M, 3dhp when every clip is MPI-INF-3DHP, else
    frames (frame-wise scores only, as the authors' AMASS validation)."""
    subsets = {s.subset for s in seqs}
    if subsets == {"Human3.6M"}:
        return "h36m"
    if subsets == {"MPI-INF-3DHP"}:
        return "3dhp"
    return "frames"


# ------------------------------------------------------------------ windows and predictions


def window_inputs(seq: EvalSequence, centres: np.ndarray, in_strides: np.ndarray | int,
                  spec: WindowSpec, align: str = "global",
                  keyframes: KeyframeRule | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Model inputs of the windows centred on `centres` (K,) of `seq`: pose_2d
    (K, M, J, 2) float32 (zero at non-key-frames) and keyframe_mask (K, M) bool.
    align "global": key-frames where ``frame_start + frame`` is a multiple of s_in;
    "centre": where ``frame - centre`` is; `keyframes`, when given, decides instead
    (``uplift.adaptive``'s mixed strides). Grid frames outside the clip repeat the first
    / last grid frame inside it."""
    centres = np.asarray(centres, dtype=np.int64)
    s_in = np.broadcast_to(np.asarray(in_strides, dtype=np.int64), centres.shape)
    grid = centres[:, None] + spec.offsets()[None]
    frames = grid_frames(centres, len(seq), spec)      # the training windows' edge rule
    if keyframes is not None:
        mask = keyframes(grid)
    elif align == "global":
        mask = (grid + seq.frame_start) % s_in[:, None] == 0
    elif align == "centre":
        mask = (grid - centres[:, None]) % s_in[:, None] == 0
    else:
        raise ValueError(f"align must be global or centre, got {align!r}")
    pose = np.where(mask[..., None, None], seq.pose_2d[frames], 0.0).astype(np.float32)
    return pose, mask


@torch.no_grad()
def predict_centre(model: UpliftUpsample, pose_2d: torch.Tensor, mask: torch.Tensor,
                   perm: torch.Tensor, flip_average: bool = True) -> torch.Tensor:
    """(B, J, 3) centre predictions; with `flip_average` the mean of the prediction and
    the un-mirrored prediction of the mirrored input.

    Parameters
    ----------
    model : the model (in the mode the caller set)
    pose_2d : tensor (B, M, J, 2), normalised 2D; mask : bool (B, M), True at key-frames
    perm : LongTensor (J,), the joint set's flip permutation
    """
    _, centre = model(pose_2d, mask)
    if not flip_average:
        return centre
    _, mirrored = model(mirror_points(pose_2d, perm), mask)
    return (centre + mirror_points(mirrored, perm)) / 2


#: the key-frames of grid frames: (K, M) clip frame indices (also outside) -> (K, M) bool
KeyframeRule = Callable[[np.ndarray], np.ndarray]
#: a hook on one job's centre predictions: (its clip, the job, (K, J, 3)) -> (K, J, 3)
Post = Callable[[EvalSequence, "_Job", np.ndarray], np.ndarray]


@dataclass
class _Job:
    seq: int                 # index into the sequence list
    centres: np.ndarray      # (K,)
    in_strides: np.ndarray   # (K,)
    align: str
    keyframes: KeyframeRule | None = None   # replaces the s_in rule when given


def _batches(seqs: Sequence[EvalSequence], jobs: Sequence[_Job], spec: WindowSpec,
             batch_size: int) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """Model inputs of all jobs' windows in order, in batches of `batch_size`."""
    pend2, pendm, count = [], [], 0
    for job in jobs:
        for a in range(0, len(job.centres), batch_size):
            p2, m = window_inputs(seqs[job.seq], job.centres[a:a + batch_size],
                                  job.in_strides[a:a + batch_size], spec, job.align,
                                  job.keyframes)
            pend2.append(p2)
            pendm.append(m)
            count += len(p2)
            while count >= batch_size:
                p2, m = np.concatenate(pend2), np.concatenate(pendm)
                yield p2[:batch_size], m[:batch_size]
                pend2, pendm, count = [p2[batch_size:]], [m[batch_size:]], count - batch_size
    if count:
        yield np.concatenate(pend2), np.concatenate(pendm)


def predict_jobs(model: UpliftUpsample, seqs: Sequence[EvalSequence], jobs: Sequence[_Job],
                 spec: WindowSpec, flip_perm: Sequence[int], flip_average: bool = True,
                 batch_size: int = 512, device: str | torch.device = "cpu",
                 on_batch: Callable[[int], None] | None = None, post: Post | None = None
                 ) -> list[np.ndarray]:
    """Centre predictions (K, J, 3) float64 of every job's windows; `on_batch` is called
    with the number of windows of each batch done; ``post(seq, job, pred)`` (e.g.
    ``uplift.refine.job_refinement``) replaces each job's predictions."""
    model.eval()
    perm = torch.as_tensor(list(flip_perm), dtype=torch.long, device=device)
    out = []
    for p2, m in _batches(seqs, jobs, spec, batch_size):
        pred = predict_centre(model, torch.from_numpy(p2).to(device),
                              torch.from_numpy(m).to(device), perm, flip_average)
        out.append(pred.double().cpu().numpy())
        if on_batch is not None:
            on_batch(len(p2))
    flat = np.concatenate(out) if out else np.zeros((0, 0, 3))
    ends = np.cumsum([len(j.centres) for j in jobs])
    preds = np.split(flat, ends[:-1]) if len(jobs) else []
    if post is None:
        return preds
    return [post(seqs[j.seq], j, p) for j, p in zip(jobs, preds, strict=True)]


def interpolate_frames(known: np.ndarray, values: np.ndarray, num_frames: int) -> np.ndarray:
    """(num_frames, ...) from values (K, ...) at increasing frame indices `known` (K,):
    linear in between, the first / last value held outside (the authors'
    ``interpolate_between_keyframes``, and their bilinear upsampling in time)."""
    known = np.asarray(known, dtype=np.float64)
    t = np.arange(num_frames, dtype=np.float64)
    right = np.clip(np.searchsorted(known, t, side="left"), 1, len(known) - 1) \
        if len(known) > 1 else np.zeros(num_frames, dtype=np.int64)
    left = np.maximum(right - 1, 0)
    span = known[right] - known[left]
    w = np.where(span > 0, (t - known[left]) / np.where(span > 0, span, 1.0), 0.0)
    w = np.clip(w, 0.0, 1.0).reshape((-1,) + (1,) * (values.ndim - 1))
    return values[left] * (1 - w) + values[right] * w


def sequence_jobs(seqs: Sequence[EvalSequence], spec: WindowSpec, s_in: int,
                  model_fps: float | None = None, *, centres: str = "grid"
                  ) -> tuple[list[EvalSequence], list[_Job], list[np.ndarray]]:
    """The test windows of every clip at key-frame stride `s_in`: (the clips as the model
    sees them (sampled down to `model_fps` when given and lower), one job per clip
    (centres at multiples of s_out, global key-frames), the full-rate frame index of each
    model-rate frame). centres "keys": a centre at every key-frame instead (the s_out =
    s_in interpolation baseline; a clip without key-frame gets one centre, frame 0)."""
    model_seqs, jobs, times = [], [], []
    for i, seq in enumerate(seqs):
        factor = 1 if model_fps is None else max(1, round(seq.fps / model_fps))
        if factor > 1:  # frames on the model's clock: global index a multiple of factor
            keep = np.nonzero((np.arange(len(seq)) + seq.frame_start) % factor == 0)[0]
            sub = replace(seq, pose_2d=seq.pose_2d[keep], pose_3d=seq.pose_3d[keep],
                          frame_start=(seq.frame_start + int(keep[0])) // factor
                          if len(keep) else 0, fps=seq.fps / factor, image_size_px=None)
        else:
            keep, sub = np.arange(len(seq)), seq
        at = np.nonzero((np.arange(len(sub)) + sub.frame_start) % s_in == 0)[0] \
            if centres == "keys" else np.arange(0, len(sub), spec.out_stride)
        at = at if len(at) else np.zeros(1, dtype=np.int64)
        model_seqs.append(sub)
        jobs.append(_Job(i, at, np.full(len(at), s_in), "global"))
        times.append(keep)
    return model_seqs, jobs, times


def full_rate_predictions(model: UpliftUpsample, seqs: Sequence[EvalSequence],
                          spec: WindowSpec, s_in: int, flip_perm: Sequence[int],
                          flip_average: bool = True, model_fps: float | None = None,
                          batch_size: int = 512, device: str | torch.device = "cpu", *,
                          centres: str = "grid",
                          keyframes: Sequence[KeyframeRule] | None = None,
                          post: Post | None = None) -> list[np.ndarray]:
    """(T, J, 3) prediction of every frame of every clip (metres, camera frame; the
    root where the model puts it: near zero, not exactly). centres: see
    ``sequence_jobs``; keyframes: one rule per clip (on the model's clock) instead of the
    s_in rule; `post`: see ``predict_jobs``."""
    model_seqs, jobs, times = sequence_jobs(seqs, spec, s_in, model_fps, centres=centres)
    rules = list(keyframes) if keyframes is not None else [None] * len(jobs)
    jobs = [_Job(k, j.centres, j.in_strides, j.align, rule)
            for k, (j, rule) in enumerate(zip(jobs, rules, strict=True))]
    preds = predict_jobs(model, model_seqs, jobs, spec, flip_perm, flip_average, batch_size,
                         device, post=post)
    out = []
    for seq, sub, job, pred, keep in zip(seqs, model_seqs, jobs, preds, times, strict=True):
        dense = interpolate_frames(job.centres, pred, len(sub))   # model-rate frames
        out.append(interpolate_frames(keep, dense, len(seq)))     # full rate
    return out


# ------------------------------------------------------------------ scores


def score_predictions(seqs: Sequence[EvalSequence], preds: Sequence[np.ndarray], s_in: int,
                      joints: JointInfo, protocol: str) -> dict[str, Any]:
    """The scores of full-rate predictions: ``all_frames`` and ``key_frames`` (frames with
    a global index that is a multiple of `s_in`) for protocol h36m / frames, and for 3dhp
    PCK / AUC / MPJPE overall and ``per_sequence``."""
    errs = [pose_errors(p, s.pose_3d, joints.root) for p, s in zip(preds, seqs, strict=True)]
    cat = {k: np.concatenate([e[k] for e in errs]) if errs else np.zeros(0)
           for k in ("mpjpe_mm", "n_mpjpe_mm", "p_mpjpe_mm")}
    key = np.concatenate([(np.arange(len(s)) + s.frame_start) % s_in == 0 for s in seqs]) \
        if seqs else np.zeros(0, bool)
    result: dict[str, Any] = {"s_in": int(s_in)}
    if protocol == "3dhp":
        cols = [joints.names.index(n) for n in MPI_PCK_JOINTS] \
            if set(MPI_PCK_JOINTS) <= set(joints.names) else list(range(len(joints.names)))
        jerr = np.concatenate([e["joints_mm"][:, cols] for e in errs])
        result["all_frames"] = {"frames": int(len(jerr)), **pck_scores(jerr),
                                "mpjpe_mm": float(np.mean(cat["mpjpe_mm"]))}
        names = np.concatenate([[s.sequence] * len(s) for s in seqs])
        result["per_sequence"] = {
            name: {"frames": int((names == name).sum()), **pck_scores(jerr[names == name]),
                   "mpjpe_mm": float(np.mean(cat["mpjpe_mm"][names == name]))}
            for name in sorted(set(names.tolist()))}
        result["pck_joints"] = [joints.names[c] for c in cols]
        return result
    actions = np.concatenate([[s.action] * len(s) for s in seqs]) \
        if protocol == "h36m" else None
    result["all_frames"] = summarise(cat, actions)
    result["key_frames"] = summarise({k: v[key] for k, v in cat.items()},
                                     None if actions is None else actions[key])
    return result


def evaluate_sequences(model: UpliftUpsample, seqs: Sequence[EvalSequence], spec: WindowSpec,
                       in_strides: Sequence[int], joints: JointInfo, protocol: str = "auto",
                       flip_average: bool = True, model_fps: float | None = None,
                       batch_size: int = 512, device: str | torch.device = "cpu",
                       annot3: str = "annot3", post: Post | None = None, *,
                       on_predictions: Callable[[int, list[np.ndarray]], None] | None = None
                       ) -> dict[str, Any]:
    """The test protocol for each s_in in `in_strides` (see the module docstring). 3dhp
    defaults to ``model_fps`` 25 Hz; the others use the clips' rate. annot3: which 3DHP
    array the corpus's 3D came from (its manifest's ``config.annot3``), for the report.
    post: a hook on the centre predictions (``predict_jobs``; the refinement).
    on_predictions: called with each s_in and its full-rate predictions (one (T, J, 3)
    array per clip), e.g. by ``uplift.experiments``."""
    protocol = detect_protocol(seqs) if protocol == "auto" else protocol
    if protocol not in PROTOCOLS[1:]:
        raise ValueError(f"protocol must be one of {', '.join(PROTOCOLS)}, got {protocol!r}")
    if protocol == "3dhp" and model_fps is None:
        model_fps = 25.0
    results = []
    for s_in in in_strides:
        preds = full_rate_predictions(model, seqs, spec, int(s_in), joints.flip_perm,
                                      flip_average, model_fps, batch_size, device, post=post)
        results.append(score_predictions(seqs, preds, int(s_in), joints, protocol))
        if on_predictions is not None:
            on_predictions(int(s_in), preds)
    report = {"protocol": protocol, "frames": spec.frames, "out_stride": spec.out_stride,
              "flip_average": flip_average, "model_fps": model_fps, "clips": len(seqs),
              "units": "mm (PCK / AUC: percent), root-relative poses", "results": results}
    if protocol == "3dhp":
        other = "univ_annot3" if annot3 == "annot3" else "annot3"
        report["ground_truth"] = (f"the corpus's joints_3d_camera: {annot3} (camera frame) "
                                  f"of the MPI-INF-3DHP test set, not {other}")
    return report


# ------------------------------------------------------------------ validation


class ValidationSet:
    """The authors' validation windows of a split: a centre every `centre_stride`-th frame
    of every clip, key-frames aligned to the centre, s_in drawn per window from
    `in_strides` with a fixed seed. ``score`` returns frame-wise MPJPE / N-MPJPE /
    P-MPJPE (mm) of the flip-averaged centre output and, with actions, the ``aw_*``
    means."""

    def __init__(self, seqs: Sequence[EvalSequence], spec: WindowSpec,
                 in_strides: Sequence[int], joints: JointInfo, centre_stride: int = 8,
                 actions: bool | None = None, seed: int = 0) -> None:
        self.seqs, self.spec, self.joints = list(seqs), spec, joints
        self.actions = detect_protocol(self.seqs) == "h36m" if actions is None else actions
        rng = np.random.default_rng(seed)
        self.jobs = []
        for i, seq in enumerate(self.seqs):
            centres = np.arange(0, len(seq), centre_stride)
            strides = np.asarray(in_strides)[rng.integers(len(in_strides), size=len(centres))]
            self.jobs.append(_Job(i, centres, strides, "centre"))

    def __len__(self) -> int:
        return sum(len(j.centres) for j in self.jobs)

    def score(self, model: UpliftUpsample, flip_average: bool = True, batch_size: int = 512,
              device: str | torch.device = "cpu",
              on_batch: Callable[[int], None] | None = None,
              ranks: Ranks = SINGLE, post: Post | None = None) -> dict[str, float]:
        """The scores (mm); a data-parallel run's ranks each predict every world-th window
        (``Ranks.rows``) and gather the predictions in their order, so every rank gets
        the scores one process would; `post`: see ``predict_jobs``."""
        preds = self._predict(model, flip_average, batch_size, device, on_batch, ranks, post)
        errs = [pose_errors(p, self.seqs[j.seq].pose_3d[j.centres], self.joints.root)
                for p, j in zip(preds, self.jobs, strict=True)]
        cat = {k: np.concatenate([e[k] for e in errs]) for k in _POSE_METRICS}
        actions = np.concatenate([[self.seqs[j.seq].action] * len(j.centres)
                                  for j in self.jobs]) if self.actions else None
        out = summarise(cat, actions)
        out.pop("per_action", None)
        out.pop("frames", None)
        return out

    def _predict(self, model: UpliftUpsample, flip_average: bool, batch_size: int,
                 device: str | torch.device, on_batch: Callable[[int], None] | None,
                 ranks: Ranks, post: Post | None = None) -> list[np.ndarray]:
        """Centre predictions of every job's windows, this rank's share predicted here."""
        if not ranks.parallel:
            return predict_jobs(model, self.seqs, self.jobs, self.spec,
                                self.joints.flip_perm, flip_average, batch_size, device,
                                on_batch, post)
        ends = np.cumsum([len(j.centres) for j in self.jobs])
        mine = np.zeros(int(ends[-1]) if len(ends) else 0, dtype=bool)
        mine[ranks.rows(len(mine))] = True
        jobs = [_Job(j.seq, j.centres[sel], j.in_strides[sel], j.align)
                for j, sel in zip(self.jobs, np.split(mine, ends[:-1]), strict=True)]
        part = predict_jobs(model, self.seqs, jobs, self.spec, self.joints.flip_perm,
                            flip_average, batch_size, device, on_batch, post)
        flat = np.concatenate(part) if part else np.zeros((0, len(self.joints.names), 3))
        return np.split(ranks.join_rows(flat, len(mine)), ends[:-1])


# ------------------------------------------------------------------ quick scores


@torch.no_grad()
def evaluate(model: UpliftUpsample, loader: Iterable[dict[str, torch.Tensor]],
             perm: torch.Tensor, device: str | torch.device = "cpu", flip_average: bool = True,
             max_batches: int = 0, root: int = 0) -> dict[str, float]:
    """Centre-frame MPJPE, N-MPJPE, P-MPJPE (mm), PCK at 150 mm and AUC (5:5:150 mm) over
    the batches of a PoseWindows loader: a quick score (the paper's protocol is
    ``evaluate_sequences``).

    Parameters
    ----------
    model : the model to score (set to eval mode); device : where it runs
    loader : batches of ``pose_2d`` (B, M, J, 2), ``keyframe_mask`` (B, M) and ``pose_3d``
        (B, M, J, 3) root-relative metres (e.g. ``loader.make_loader``)
    perm : LongTensor (J,), the flip permutation; root : int, the root joint
    flip_average : see ``predict_centre``; max_batches : only the first ones (0: all)
    """
    model.eval()
    keys = ("mpjpe_mm", "n_mpjpe_mm", "p_mpjpe_mm", "pck150", "auc")
    sums, count = dict.fromkeys(keys, 0.0), 0
    for i, batch in enumerate(loader):
        if max_batches and i >= max_batches:
            break
        p2, mask = batch["pose_2d"].to(device), batch["keyframe_mask"].to(device)
        target = batch["pose_3d"][:, batch["pose_3d"].shape[1] // 2].to(device)
        pred = predict_centre(model, p2, mask, perm.to(device), flip_average)
        n = p2.shape[0]
        sums["mpjpe_mm"] += 1000 * float(mpjpe(pred, target, root)) * n
        sums["n_mpjpe_mm"] += 1000 * float(n_mpjpe(pred, target, root)) * n
        sums["p_mpjpe_mm"] += 1000 * float(p_mpjpe(pred, target)) * n
        within = pck_scores(1000 * joint_errors(pred, target, root).double().cpu().numpy())
        sums["pck150"] += within["pck150_pct"] / 100 * n
        sums["auc"] += within["auc_5_150_pct"] / 100 * n
        count += n
    return {k: v / max(count, 1) for k, v in sums.items()}
