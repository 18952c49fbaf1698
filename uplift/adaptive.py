"""Adaptive input stride: read 2D poses at a long stride by default and at a short one
where the body moves fast (the paper's supplementary, section "Adaptive Input Stride",
and its WalkDog figure).

What the paper says: one trained multi-stride model supports several input strides, and
a change of s_in only changes which frames are read for 2D pose estimation, so it can
change online; "By thresholding the pose velocity v_t from the 3D pose estimates, e.g.
with 0.5 m/s, we can identify this video section and switch from s_in = 20 to s_in = 5.
Only when the velocity drops below the threshold for a fixed number of frames, we switch
back to the more efficient input stride." (N = 351, s_out = 5 in their figure.)

What this module does, and where it had to choose:

1. Velocity: ``uplift.speed.pose_velocity`` (the paper's relative pose velocity, m/s) of
   the model's own 3D estimates at every frame of the model's clock.
2. Which estimates (a choice): those of the same model run at the long stride (the
   protocol of ``uplift.evaluate``: windows centred at multiples of s_out, flip-averaged
   centre outputs, linear in between). The long-stride key-frames are read in any case,
   and an estimate that depends on the switch itself cannot exist when the switch is
   decided (a centred window at t reads frames up to t + (N - 1) / 2). As every estimate
   of the protocol, the one at frame t needs the long-stride key-frames up to
   t + (N - 1) / 2: a latency of half a window, not a look at later estimates.
3. Switch (causal, with hysteresis; ``switch_modes``): the clip starts at the long
   stride; frame t is fast when v_t > threshold; the short stride holds from a fast
   frame on until `hold_frames` frames in a row were not fast (v_t <= threshold, or no
   velocity: the first frame), and the frame that completes them is long again. The mode
   of frame t is the one after seeing v_t and depends on v_0 .. v_t only. The paper gives
   no hold length: it is an option, in frames of the model's clock.
4. Key-frames read (``ReadSchedule``): the frame with global index g (clip start in its
   recording + index, as the protocol's key-frames) is read when g is a multiple of the
   long stride, or when its mode is short and g is a multiple of the short stride. Grid
   frames outside the clip take the mode of the nearest frame inside it (the protocol
   repeats those frames' poses). With a short stride dividing the long one (20 and 5)
   the long-stride key-frames stay read everywhere.
5. The adaptive estimate: the same protocol with those key-frames (windows across a
   switch see both strides: the model takes any key-frame mask); the same model.
6. Share of 2D poses read: frames read / frames of the clips on the model's clock (a
   fixed stride s reads about 1 / s of them).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch

from mocap_pipeline.errors import ConfigError

from .evaluate import EvalSequence, JointInfo, Post, full_rate_predictions, sequence_jobs
from .model import UpliftUpsample
from .speed import pose_velocity


@dataclass(frozen=True)
class AdaptiveSetting:
    """One adaptive input-stride setting: threshold_m_s (relative pose velocity, m/s),
    hold_frames (frames of the model's clock below it before switching back), and the
    long and short key-frame strides (frames)."""

    threshold_m_s: float = 0.5
    hold_frames: int = 25
    long_stride: int = 20
    short_stride: int = 5

    def check(self, trained: Sequence[int] = ()) -> None:
        """ConfigError naming the option of a bad value; `trained`: the model's training
        strides (the adaptive strides must be among them)."""
        if not (math.isfinite(self.threshold_m_s) and self.threshold_m_s >= 0):
            raise ConfigError(f"--adaptive-threshold must be >= 0 m/s, got "
                              f"{self.threshold_m_s}")
        if self.hold_frames < 1:
            raise ConfigError(f"--adaptive-hold must be >= 1 frame, got {self.hold_frames}")
        if not 1 <= self.short_stride < self.long_stride:
            raise ConfigError("--adaptive-strides takes LONG SHORT with LONG > SHORT >= 1, "
                              f"got {self.long_stride} {self.short_stride}")
        untrained = [s for s in (self.long_stride, self.short_stride)
                     if trained and s not in trained]
        if untrained:
            raise ConfigError(f"--adaptive-strides {untrained} not among the model's "
                              f"training strides {list(trained)}: the switch needs one "
                              "model trained for both strides")

    @property
    def label(self) -> str:
        return (f"adaptive {self.long_stride}->{self.short_stride}, "
                f"{self.threshold_m_s:g} m/s, hold {self.hold_frames}")

    def to_dict(self) -> dict[str, float | int]:
        return {"threshold_m_s": self.threshold_m_s, "hold_frames": self.hold_frames,
                "long_stride": self.long_stride, "short_stride": self.short_stride}


def switch_modes(velocity_m_s: np.ndarray, threshold_m_s: float, hold_frames: int
                 ) -> np.ndarray:
    """(T,) bool, True where the short stride is used: from each frame with
    v_t > threshold up to the frame before the `hold_frames`-th frame in a row that is not
    (see the module docstring). Causal: entry t depends on velocity[:t + 1] only.

    Parameters
    ----------
    velocity_m_s : array (T,), relative pose velocity per frame (m/s; NaN: not fast)
    threshold_m_s : float, m/s
    hold_frames : int >= 1
    """
    v = np.asarray(velocity_m_s, dtype=np.float64)
    frames = np.arange(len(v))
    fast = np.nan_to_num(v, nan=-np.inf) > threshold_m_s
    # the last fast frame at or before each frame (-hold when none yet)
    last_fast = np.maximum.accumulate(np.where(fast, frames, -hold_frames)) if len(v) \
        else frames
    return frames - last_fast < hold_frames


@dataclass
class ReadSchedule:
    """The 2D poses read of one clip: `short` (T,) bool, the mode of each frame; a frame
    is read when its global index (``frame_start`` + index) is a multiple of
    `long_stride`, or of `short_stride` where the mode is short. Called with grid frames
    (any shape, clip indices, also outside the clip) it returns their key-frame mask, an
    ``uplift.evaluate`` key-frame rule."""

    short: np.ndarray
    frame_start: int
    long_stride: int
    short_stride: int

    def __call__(self, frames: np.ndarray) -> np.ndarray:
        frames = np.asarray(frames, dtype=np.int64)
        g = frames + self.frame_start
        mode = self.short[np.clip(frames, 0, len(self.short) - 1)] if len(self.short) \
            else np.zeros(frames.shape, dtype=bool)
        return (g % self.long_stride == 0) | (mode & (g % self.short_stride == 0))

    def read(self) -> np.ndarray:
        """(T,) bool, the clip's frames whose 2D pose is read."""
        return self(np.arange(len(self.short)))

    def runs(self) -> list[list[int]]:
        """The stride timeline: [start, stop, stride] for each run of one mode."""
        if not len(self.short):
            return []
        cut = np.nonzero(np.diff(self.short.astype(np.int8)))[0] + 1
        starts, stops = np.r_[0, cut], np.r_[cut, len(self.short)]
        return [[int(a), int(b), self.short_stride if self.short[a] else self.long_stride]
                for a, b in zip(starts, stops, strict=True)]


def fixed_schedule(seq: EvalSequence, s_in: int) -> ReadSchedule:
    """The 2D poses a fixed stride `s_in` reads (the protocol's key-frames)."""
    return ReadSchedule(np.zeros(len(seq), dtype=bool), seq.frame_start, s_in, s_in)


def plan_schedules(model_seqs: Sequence[EvalSequence], velocities: Sequence[np.ndarray],
                   setting: AdaptiveSetting) -> list[ReadSchedule]:
    """One ReadSchedule per clip (on the model's clock) from the velocities (T,) m/s of
    its long-stride estimates."""
    return [ReadSchedule(switch_modes(v, setting.threshold_m_s, setting.hold_frames),
                         seq.frame_start, setting.long_stride, setting.short_stride)
            for seq, v in zip(model_seqs, velocities, strict=True)]


def long_stride_velocities(full_rate: Sequence[np.ndarray], times: Sequence[np.ndarray],
                           model_seqs: Sequence[EvalSequence], root: int) -> list[np.ndarray]:
    """(T_model,) velocity (m/s) of each clip's estimates on the model's clock, from its
    full-rate estimates (T, J, 3) m; `times`: the full-rate frame of each model-clock
    frame, `model_seqs`: the clips on the model's clock (both ``sequence_jobs``)."""
    return [pose_velocity(pred[keep], root, sub.fps)
            for pred, keep, sub in zip(full_rate, times, model_seqs, strict=True)]


@dataclass
class AdaptiveRun:
    """The adaptive estimates of the clips: `predictions` (T, J, 3) per clip at full rate
    (metres), `schedules` (the key-frames read, model clock), `velocities` (T_model,)
    m/s of the long-stride estimates the switch saw."""

    setting: AdaptiveSetting
    predictions: list[np.ndarray]
    schedules: list[ReadSchedule]
    velocities: list[np.ndarray]

    @property
    def frames_read(self) -> int:
        return int(sum(s.read().sum() for s in self.schedules))

    @property
    def share_read(self) -> float:
        """Frames read / frames of the clips (model clock)."""
        total = sum(len(s.short) for s in self.schedules)
        return self.frames_read / total if total else math.nan


def adaptive_predictions(model: UpliftUpsample, seqs: Sequence[EvalSequence], spec,
                         setting: AdaptiveSetting, joints: JointInfo, *,
                         flip_average: bool = True, model_fps: float | None = None,
                         batch_size: int = 512, device: str | torch.device = "cpu",
                         velocities: Sequence[np.ndarray] | None = None,
                         post: Post | None = None) -> AdaptiveRun:
    """The adaptive estimates of every clip (the module docstring, steps 1-5).

    Parameters
    ----------
    model : the trained multi-stride model; spec : its WindowSpec (frames, s_out)
    seqs : the clips; setting : the AdaptiveSetting
    joints : JointInfo (root, flip permutation)
    flip_average, model_fps, batch_size, device : as ``uplift.evaluate.evaluate_sequences``
    velocities : per clip (T_model,) m/s of its long-stride estimates when already known
        (``long_stride_velocities`` of the evaluation's fixed-stride pass), else the
        long-stride estimates are predicted here
    post : a hook on the centre predictions (``predict_jobs``; the refinement), of the
        long-stride pass the switch reads as of the adaptive pass (as ``evaluate``'s
        fixed-stride passes, whose velocities it is given)
    """
    model_seqs, _, times = sequence_jobs(seqs, spec, setting.long_stride, model_fps)
    if velocities is None:
        long_rate = full_rate_predictions(model, seqs, spec, setting.long_stride,
                                          joints.flip_perm, flip_average, model_fps,
                                          batch_size, device, post=post)
        velocities = long_stride_velocities(long_rate, times, model_seqs, joints.root)
    schedules = plan_schedules(model_seqs, velocities, setting)
    preds = full_rate_predictions(model, seqs, spec, setting.long_stride, joints.flip_perm,
                                  flip_average, model_fps, batch_size, device,
                                  keyframes=schedules, post=post)
    return AdaptiveRun(setting, preds, schedules, list(velocities))


def schedule_summary(names: Sequence[str], schedules: Sequence[ReadSchedule]
                     ) -> list[dict]:
    """Per clip: name, frames, frames read, switches to the short stride and the stride
    timeline (``ReadSchedule.runs``), for reports and ``predict``'s metadata."""
    out = []
    for name, sched in zip(names, schedules, strict=True):
        runs = sched.runs()
        out.append({"name": name, "frames": len(sched.short),
                    "frames_read": int(sched.read().sum()),
                    "switches_to_short": sum(1 for r in runs if r[2] == sched.short_stride
                                             and sched.short_stride != sched.long_stride),
                    "runs": runs})
    return out
