"""The command-line options of the experiments (``uplift evaluate`` and ``uplift
predict``; ``uplift.experiments``, ``uplift.adaptive``) and the settings they make."""

from __future__ import annotations

import argparse
import itertools
from collections.abc import Sequence
from typing import Any

#: the paper's threshold, and one below and above it for the trade-off
DEFAULT_THRESHOLDS_M_S = (0.25, 0.5, 1.0)
DEFAULT_HOLD_FRAMES = 25


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
    return value


def adaptive_args(p: argparse.ArgumentParser, several: bool) -> None:
    """--adaptive and its settings; `several`: thresholds and holds take several values
    (evaluate: every combination is a setting)."""
    many = {"nargs": "+"} if several else {}
    p.add_argument("--adaptive", action="store_true", help="adaptive input stride: "
                   "key-frames at the long stride, at the short one where the velocity of "
                   "the model's long-stride 3D estimates exceeds the threshold (causal, "
                   "with hysteresis; uplift.adaptive)" + (": scores against the share of "
                   "2D poses read, for the fixed strides and every setting, and stride "
                   "timelines" if several else ""))
    p.add_argument("--adaptive-strides", type=int, nargs=2, default=None,
                   metavar=("LONG", "SHORT"), help="the long (default) and short key-frame "
                   "strides, frames (default: the largest and smallest of training)")
    p.add_argument("--adaptive-threshold", type=float, **many,
                   default=list(DEFAULT_THRESHOLDS_M_S) if several else 0.5,
                   metavar="M_S", help="relative pose velocity (m/s) above which the short "
                   "stride is used (default " + (" ".join(map(str, DEFAULT_THRESHOLDS_M_S))
                                                 if several else "0.5, the paper's") + ")")
    p.add_argument("--adaptive-hold", type=int, **many,
                   default=[DEFAULT_HOLD_FRAMES] if several else DEFAULT_HOLD_FRAMES,
                   metavar="FRAMES", help="frames in a row at or below the threshold before "
                   f"switching back to the long stride (default {DEFAULT_HOLD_FRAMES}; "
                   "frames of the model's clock)")


def experiment_args(p: argparse.ArgumentParser) -> None:
    """The options evaluate adds to the paper's protocol."""
    p.add_argument("--upsample", choices=("model", "interpolate"), default="model",
                   help="interpolate: also score the key-frame predictions linearly "
                   "interpolated to every frame (s_out = s_in, the paper's baseline) beside "
                   "the model's own upsampling, per s_in, key-frames and all frames")
    adaptive_args(p, several=True)
    p.add_argument("--timelines", type=int, default=6, metavar="N", help="clips whose "
                   "stride timeline --adaptive draws (those switching most; default 6)")
    p.add_argument("--speed", action="store_true", help="MPJPE against the ground-truth "
                   "relative pose velocity in equal intervals, with the velocity CDF")
    p.add_argument("--speed-bin-width", type=_positive, default=0.1, metavar="M_S",
                   help="the velocity interval of --speed (m/s, default 0.1)")
    p.add_argument("--3dhp-root", dest="mpi_root", default=None, metavar="ROOT",
                   help="MPI-INF-3DHP test set folder (TS1 ... TS6/annot_data.mat): adds "
                   "the per-activity rows (activity_annotation) to the per-joint-group "
                   "tables protocol 3dhp prints")


def adaptive_settings(args: argparse.Namespace, trained: Sequence[int]) -> list[Any]:
    """The AdaptiveSettings of the options (every threshold x hold), checked against the
    training strides `trained` (ConfigError naming the option)."""
    from .adaptive import AdaptiveSetting

    long_stride, short_stride = args.adaptive_strides or (max(trained), min(trained))
    thresholds = args.adaptive_threshold if isinstance(args.adaptive_threshold, list) \
        else [args.adaptive_threshold]
    holds = args.adaptive_hold if isinstance(args.adaptive_hold, list) \
        else [args.adaptive_hold]
    settings = [AdaptiveSetting(float(t), int(h), int(long_stride), int(short_stride))
                for t, h in itertools.product(thresholds, holds)]
    for setting in settings:
        setting.check(list(trained))
    return settings


def experiments_of(args: argparse.Namespace, trained: Sequence[int]) -> Any:
    """The Experiments of evaluate's options."""
    from .experiments import Experiments

    return Experiments(interpolate=args.upsample == "interpolate",
                       adaptive=tuple(adaptive_settings(args, trained)) if args.adaptive
                       else (),
                       speed_bin_width_m_s=args.speed_bin_width if args.speed else None,
                       mpi_root=args.mpi_root, timelines=args.timelines)
