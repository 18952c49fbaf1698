"""The experiments the paper points to, on top of the test protocol of
``uplift.evaluate`` (``uplift evaluate`` options; each adds an entry to the report):

- ``interpolate`` (``--upsample interpolate``; the paper's Table 3 baseline for methods
  with s_out = s_in): the same model's flip-averaged centre predictions at the key-frames
  only (a window centred on every key-frame), linearly interpolated to every frame (the
  first / last key-frame's prediction held before / after it: ``interpolate_frames``),
  scored on all frames and key-frames beside the model's own upsampling.
- ``adaptive`` (``--adaptive``; ``uplift.adaptive``): MPJPE against the share of 2D poses
  read, for the fixed strides evaluated and for each adaptive setting, with the stride
  timelines of the clips.
- ``speed`` (``--speed``; ``uplift.speed``): MPJPE against the ground-truth relative pose
  velocity in equal intervals, with the velocity CDF, for every fixed stride (and the
  interpolation baseline and adaptive settings when run).
- ``mpi_breakdown`` (protocol 3dhp; ``uplift.mpi_breakdown``): PCK / AUC per joint group
  and, with ``--3dhp-root``, per activity, as the dataset's evaluation scripts.

Everything is scored on the same frames as the protocol (full rate, root-relative, mm).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from mocap_pipeline.errors import ConfigError

from .adaptive import (
    AdaptiveRun,
    AdaptiveSetting,
    adaptive_predictions,
    fixed_schedule,
    long_stride_velocities,
    schedule_summary,
)
from .evaluate import (
    EvalSequence,
    JointInfo,
    Post,
    detect_protocol,
    evaluate_sequences,
    full_rate_predictions,
    score_predictions,
    sequence_jobs,
)
from .model import UpliftUpsample
from .mpi_breakdown import breakdown, frame_activities
from .scores import pose_errors
from .speed import pose_velocity, speed_bins

#: scores an adaptive / interpolation row keeps of a protocol's ``all_frames`` block
_ROW_KEYS = ("frames", "mpjpe_mm", "n_mpjpe_mm", "p_mpjpe_mm", "aw_mpjpe_mm",
             "aw_p_mpjpe_mm", "pck150_pct", "auc_0_150_pct", "auc_5_150_pct")


@dataclass
class Experiments:
    """Which experiments ``evaluate_with_experiments`` adds: `interpolate` the s_out =
    s_in baseline; `adaptive` the settings to evaluate; `speed_bin_width_m_s` the velocity
    interval (None: no speed table); `mpi_root` the MPI-INF-3DHP test set folder for the
    per-activity tables; `timelines` how many clips' stride timelines the report keeps."""

    interpolate: bool = False
    adaptive: tuple[AdaptiveSetting, ...] = ()
    speed_bin_width_m_s: float | None = None
    mpi_root: str | Path | None = None
    timelines: int = 6


@dataclass
class _Run:
    """How the model is run (as ``evaluate_sequences``)."""

    spec: Any
    joints: JointInfo
    protocol: str
    flip_average: bool
    model_fps: float | None
    batch_size: int
    device: str | torch.device
    post: Post | None = None   # the refinement, applied to every pass

    def predict(self, model: UpliftUpsample, seqs: Sequence[EvalSequence], s_in: int,
                **kw: Any) -> list[np.ndarray]:
        return full_rate_predictions(model, seqs, self.spec, s_in, self.joints.flip_perm,
                                     self.flip_average, self.model_fps, self.batch_size,
                                     self.device, post=self.post, **kw)


class _Collector:
    """What the experiments keep of each fixed-stride pass (``on_predictions``): per-frame
    MPJPE (mm), joint errors for 3dhp, the long strides' estimate velocities."""

    def __init__(self, seqs: Sequence[EvalSequence], run: _Run, long_strides: set[int]):
        self.seqs, self.run, self.long_strides = seqs, run, long_strides
        self.mpjpe: dict[int, np.ndarray] = {}
        self.joint_err: dict[int, np.ndarray] = {}
        self.velocities: dict[int, list[np.ndarray]] = {}

    def __call__(self, s_in: int, preds: list[np.ndarray]) -> None:
        errs = [pose_errors(p, s.pose_3d, self.run.joints.root)
                for p, s in zip(preds, self.seqs, strict=True)]
        self.mpjpe[s_in] = _cat([e["mpjpe_mm"] for e in errs])
        if self.run.protocol == "3dhp":
            self.joint_err[s_in] = np.concatenate([e["joints_mm"] for e in errs])
        if s_in in self.long_strides:
            model_seqs, _, times = sequence_jobs(self.seqs, self.run.spec, s_in,
                                                 self.run.model_fps)
            self.velocities[s_in] = long_stride_velocities(preds, times, model_seqs,
                                                           self.run.joints.root)


def _cat(parts: Sequence[np.ndarray]) -> np.ndarray:
    return np.concatenate(parts) if len(parts) else np.zeros(0)


def _row(block: dict[str, Any]) -> dict[str, Any]:
    return {k: block[k] for k in _ROW_KEYS if k in block}


def evaluate_with_experiments(model: UpliftUpsample, seqs: Sequence[EvalSequence], spec,
                              in_strides: Sequence[int], joints: JointInfo,
                              experiments: Experiments, *, protocol: str = "auto",
                              flip_average: bool = True, model_fps: float | None = None,
                              batch_size: int = 512, device: str | torch.device = "cpu",
                              annot3: str = "annot3", post: Post | None = None
                              ) -> dict[str, Any]:
    """``evaluate_sequences``'s report with the entries of `experiments` added
    (``interpolate``, ``adaptive``, ``speed``, ``mpi_breakdown``; the module docstring).

    Parameters
    ----------
    model, seqs, spec, in_strides, joints : as ``uplift.evaluate.evaluate_sequences``
    experiments : Experiments, what to add
    protocol, flip_average, model_fps, batch_size, device, annot3, post : as there (post
        applies to the experiments' passes too)
    """
    protocol = detect_protocol(seqs) if protocol == "auto" else protocol
    if experiments.mpi_root is not None and protocol != "3dhp":
        raise ConfigError(f"--3dhp-root {experiments.mpi_root}: per-activity scores are "
                          f"for the MPI-INF-3DHP test set (protocol 3dhp), not {protocol}")
    if protocol == "3dhp" and model_fps is None:
        model_fps = 25.0
    run = _Run(spec, joints, protocol, flip_average, model_fps, batch_size, device, post)
    collector = _Collector(seqs, run, {a.long_stride for a in experiments.adaptive})
    # the per-frame errors only where a table reads them (a plain evaluate: never)
    keep = bool(experiments.adaptive) or experiments.speed_bin_width_m_s is not None \
        or protocol == "3dhp"
    report = evaluate_sequences(model, seqs, spec, in_strides, joints, protocol, flip_average,
                                model_fps, batch_size, device, annot3, post,
                                on_predictions=collector if keep else None)
    series = {f"s_in {s}": e for s, e in collector.mpjpe.items()}
    if experiments.interpolate:
        report["interpolate"], more = interpolation_entry(model, seqs, in_strides, run)
        series.update(more)
    if experiments.adaptive:
        report["adaptive"], more = adaptive_entry(model, seqs, report, collector, run,
                                                  experiments)
        series.update(more)
    if experiments.speed_bin_width_m_s is not None:
        velocity = _cat([pose_velocity(s.pose_3d, joints.root, s.fps) for s in seqs])
        report["speed"] = speed_bins(velocity, series, experiments.speed_bin_width_m_s)
    if protocol == "3dhp":
        report["mpi_breakdown"] = mpi_entry(seqs, collector, joints, experiments.mpi_root)
    return report


def interpolation_entry(model: UpliftUpsample, seqs: Sequence[EvalSequence],
                        in_strides: Sequence[int], run: _Run
                        ) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """(the ``interpolate`` report entry: per s_in the protocol's scores of the key-frame
    predictions interpolated to every frame; their per-frame MPJPE by label)."""
    results, series = [], {}
    for s_in in in_strides:
        preds = run.predict(model, seqs, int(s_in), centres="keys")
        results.append(score_predictions(seqs, preds, int(s_in), run.joints, run.protocol))
        series[f"s_in {s_in}, interpolated"] = _cat(
            [pose_errors(p, s.pose_3d, run.joints.root)["mpjpe_mm"]
             for p, s in zip(preds, seqs, strict=True)])
    what = ("the model's flip-averaged centre predictions at the key-frames only (a window "
            "centred on each key-frame), linearly interpolated to every frame (s_out = "
            "s_in, the paper's baseline for methods without upsampling)")
    return {"what": what, "results": results}, series


def adaptive_entry(model: UpliftUpsample, seqs: Sequence[EvalSequence],
                   report: dict[str, Any], collector: _Collector, run: _Run,
                   experiments: Experiments
                   ) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """(the ``adaptive`` report entry: fixed-stride and adaptive rows of scores and share
    of 2D poses read, the clips' stride timelines, the first setting's timelines drawn;
    the adaptive settings' per-frame MPJPE by label)."""
    model_seqs, _, _ = sequence_jobs(seqs, run.spec, 1, run.model_fps)
    total = sum(len(s) for s in model_seqs)
    fixed = []
    for r in report["results"]:
        read = sum(int(fixed_schedule(s, r["s_in"]).read().sum()) for s in model_seqs)
        fixed.append({"s_in": r["s_in"], "frames_read": read,
                      "share_read_pct": 100 * read / max(total, 1), **_row(r["all_frames"])})
    rows, series, runs = [], {}, []
    for setting in experiments.adaptive:
        got = adaptive_predictions(model, seqs, run.spec, setting, run.joints,
                                   flip_average=run.flip_average, model_fps=run.model_fps,
                                   batch_size=run.batch_size, device=run.device,
                                   velocities=collector.velocities.get(setting.long_stride),
                                   post=run.post)
        scores = score_predictions(seqs, got.predictions, setting.long_stride, run.joints,
                                   run.protocol)["all_frames"]
        rows.append({"label": setting.label, **setting.to_dict(),
                     "frames_read": got.frames_read, "share_read_pct": 100 * got.share_read,
                     **_row(scores),
                     "sequences": schedule_summary([s.name for s in seqs], got.schedules)})
        series[setting.label] = _cat([pose_errors(p, s.pose_3d, run.joints.root)["mpjpe_mm"]
                                      for p, s in zip(got.predictions, seqs, strict=True)])
        runs.append(got)
    entry = {"what": "share of 2D poses read (frames read / frames, model clock) and "
                     "scores on all frames; uplift.adaptive says how the stride switches",
             "frames": total, "fixed": fixed, "settings": rows,
             "timelines": timelines(seqs, model_seqs, runs[0], collector, series,
                                    experiments.timelines)}
    return entry, series


def timelines(seqs: Sequence[EvalSequence], model_seqs: Sequence[EvalSequence],
              got: AdaptiveRun, collector: _Collector, series: dict[str, np.ndarray],
              count: int) -> list[dict[str, Any]]:
    """The stride timelines of up to `count` clips for a figure (those with the most
    short-stride frames, in clip order): velocity of the long-stride estimates (model
    clock), the stride per frame, and per-frame MPJPE at full rate of the long and short
    fixed strides (when evaluated) and of the adaptive setting."""
    setting = got.setting
    short = np.array([int(s.short.sum()) for s in got.schedules])
    chosen = sorted(np.argsort(-short, kind="stable")[:count].tolist())
    ends = np.cumsum([0] + [len(s) for s in seqs])
    curves = {f"s_in {s}": collector.mpjpe.get(s)
              for s in (setting.long_stride, setting.short_stride)}
    curves[setting.label] = series[setting.label]
    out = []
    for i in chosen:
        lo, hi = ends[i], ends[i + 1]
        out.append({"name": seqs[i].name, "fps": seqs[i].fps, "model_fps": model_seqs[i].fps,
                    "threshold_m_s": setting.threshold_m_s, "label": setting.label,
                    "short_stride": setting.short_stride,
                    "velocity_m_s": np.round(got.velocities[i], 4).tolist(),
                    "runs": got.schedules[i].runs(),
                    "mpjpe_mm": {k: np.round(v[lo:hi], 2).tolist()
                                 for k, v in curves.items() if v is not None}})
    return out


def mpi_entry(seqs: Sequence[EvalSequence], collector: _Collector, joints: JointInfo,
              root: str | Path | None) -> dict[str, Any]:
    """The ``mpi_breakdown`` report entry: ``breakdown`` per evaluated s_in."""
    sequences = np.concatenate([[s.sequence] * len(s) for s in seqs]) if seqs else \
        np.zeros(0, dtype=str)
    activities = frame_activities(seqs, root) if root is not None else None
    results = [{"s_in": s_in, **breakdown(err, joints.names, sequences, activities)}
               for s_in, err in collector.joint_err.items()]
    what = ("PCK / AUC per joint group as the dataset's mpii_compute_3d_pck (Head, Neck, "
            "Shou, Elbow, Wrist, Hip, Knee, Ankle; Total: their 14 joints) and our body "
            "parts head (head top, neck), torso (shoulders, hips), arms (elbows, wrists), "
            "legs (knees, ankles); MPJPE over all joints; ")
    what += (f"activities from activity_annotation of {root}" if root is not None else
             "no per-activity rows: give --3dhp-root (the test set's TS1 ... TS6 folder)")
    return {"what": what, "results": results}
