"""Pictures of training and evaluation (matplotlib, the ``viz`` extra; plain ``Figure``
objects, no pyplot, so headless and nothing left open):

- ``learning_curve_figure``: the training loss and the validation metrics of a run's
  history rows against the step, the mean-pose and zero-pose baselines
  (``uplift.baselines``) as horizontal lines; ``write_learning_curve`` puts it in the run
  folder (``learning_curve.png``) when training ends or is interrupted.
- ``evaluation_figure``: an ``uplift evaluate`` report's scores per key-frame stride s_in
  (all frames against key-frames) and per action (Human3.6M) or per sequence
  (MPI-INF-3DHP).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from mocap_pipeline.report.viz import VizMissing, new_figure

from .baselines import run_baselines

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from .training import Training

LEARNING_CURVE = "learning_curve.png"
#: validation scores of the history rows drawn, with their legend labels
VAL_CURVES = {"mpjpe_mm": "val MPJPE", "n_mpjpe_mm": "val N-MPJPE",
              "p_mpjpe_mm": "val P-MPJPE", "aw_mpjpe_mm": "val AW-MPJPE",
              "aw_n_mpjpe_mm": "val AW-N-MPJPE", "aw_p_mpjpe_mm": "val AW-P-MPJPE"}
LOSS_LABEL = "training loss x 1000 (mean joint error, mm)"
BASELINE_LABELS = {"mean_pose_mpjpe_mm": "mean training pose, val MPJPE",
                   "zero_pose_mpjpe_mm": "zero pose, val MPJPE"}


def _finite(values: Sequence[float]) -> list[float]:
    return [v for v in values if v is not None and math.isfinite(v)]


def learning_curve_figure(history: Sequence[dict[str, Any]],
                          baselines: dict[str, float] | None = None, title: str = "",
                          best: dict[str, Any] | None = None) -> Figure:
    """One Axes, x the step (``steps`` of each row): the epoch's mean training loss
    (``train_loss_m`` x 1000, mm), every validation score of ``VAL_CURVES`` the rows hold
    (mm, at the steps validated) and `baselines` (``uplift.baselines.pose_baselines``)
    as dashed horizontal lines; log y when the values span more than 20x.

    Parameters
    ----------
    history : the run's rows (``history.json``): ``steps``, ``train_loss_m``, scores
    baselines : {"mean_pose_mpjpe_mm", "zero_pose_mpjpe_mm"} mm, or None
    title : the figure's title (e.g. the run folder)
    best : the run's best validation (``metric``, ``value``, ``step``: ``best.pt``),
        marked by a star, or None
    """
    fig = new_figure("the learning curve", figsize=(8.5, 5.2))
    ax = fig.add_subplot(1, 1, 1)
    steps = [int(r["steps"]) for r in history]
    drawn: list[float] = []
    loss = [1000 * r["train_loss_m"] for r in history]
    ax.plot(steps, loss, "o-", color="#555555", markersize=4, label=LOSS_LABEL)
    drawn += _finite(loss)
    for k, (key, label) in enumerate(VAL_CURVES.items()):
        rows = [r for r in history if r.get(key) is not None and math.isfinite(r[key])]
        if rows:
            ax.plot([r["steps"] for r in rows], [r[key] for r in rows], "o-", markersize=4,
                    color=f"C{k}", label=f"{label} (mm)")
            drawn += [r[key] for r in rows]
    for k, (key, label) in enumerate(BASELINE_LABELS.items()):
        value = (baselines or {}).get(key)
        if value is not None and math.isfinite(value):
            ax.axhline(value, linestyle="--", linewidth=1.2, color=("#8c564b", "#7f7f7f")[k],
                       label=f"{label} ({value:.1f} mm)")
            drawn.append(value)
    if best and best.get("value") is not None and math.isfinite(best["value"]):
        ax.plot([best["step"]], [best["value"]], "*", color="black", markersize=13,
                label=f"best.pt: {VAL_CURVES.get(best['metric'], best['metric'])} "
                      f"{best['value']:.1f} mm at step {best['step']}")
    if drawn and min(drawn) > 0 and max(drawn) / min(drawn) > 20:
        ax.set_yscale("log")
    ax.set(xlabel="step", ylabel="mm", title=title or "learning curve")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    fig.tight_layout()
    return fig


def write_learning_curve(t: Training, note: Callable[[str], None] | None = None
                         ) -> Path | None:
    """Draw ``t.out/learning_curve.png`` from the run's history and baselines
    (``run_baselines``); returns its path, or None when nothing was drawn: no epoch ended
    yet, or no matplotlib (`note` is told why, else a warning; told the path when drawn).

    Parameters
    ----------
    t : the Training (``uplift.training.setup``) after its steps
    note : called with one line when no figure is drawn
    """
    tell = note or (lambda text: warnings.warn(text, stacklevel=2))
    if not t.run.history:
        tell(f"no epoch ended yet: no {LEARNING_CURVE}")
        return None
    try:
        new_figure("the learning curve")
    except VizMissing as missing:
        tell(f"no {LEARNING_CURVE}: {missing}")
        return None
    fig = learning_curve_figure(t.run.history, run_baselines(t), best=t.run.best,
                                title=f"learning curve: {t.out}")
    out = Path(t.out) / LEARNING_CURVE
    fig.savefig(out, dpi=100)
    if note is not None:
        note(f"learning curve: {out}")
    return out


# ------------------------------------------------------------------ evaluation


def _pose_key(report: dict[str, Any]) -> tuple[str, str]:
    """(score key, its name) an evaluation figure draws: AW-MPJPE for Human3.6M, MPJPE
    (frame-wise) otherwise."""
    return ("aw_mpjpe_mm", "AW-MPJPE") if report["protocol"] == "h36m" else \
        ("mpjpe_mm", "MPJPE")


def _bars(ax: Axes, groups: Sequence[str], series: dict[str, list[float]]) -> None:
    """Grouped bars: one group per name of `groups`, one bar per series (label: values
    in group order; NaN: no bar), each labelled with its value."""
    width = 0.8 / max(len(series), 1)
    x = np.arange(len(groups))
    for k, (label, values) in enumerate(series.items()):
        bars = ax.bar(x + (k - (len(series) - 1) / 2) * width, values, width, label=label,
                      color=f"C{k}")
        ax.bar_label(bars, labels=[f"{v:.1f}" if math.isfinite(v) else "" for v in values],
                     fontsize=6, padding=1)
    ax.set_xticks(x, groups)


def _stride_panel(ax: Axes, report: dict[str, Any]) -> None:
    key, name = _pose_key(report)
    results = report["results"]
    series = {"all frames": [r["all_frames"].get(key, math.nan) for r in results]}
    if all("key_frames" in r for r in results):
        series["key-frames"] = [r["key_frames"].get(key, math.nan) for r in results]
    _bars(ax, [str(r["s_in"]) for r in results], series)
    ax.set(xlabel="key-frame stride s_in (frames)", ylabel=f"{name} (mm)",
           title=f"{name} per s_in (lower is better)")
    ax.legend(fontsize=8)


def _per_group(report: dict[str, Any]) -> tuple[str, dict[str, dict]] | None:
    """(what the groups are, {s_in label: {group: scores}}) of the all-frames scores per
    action (h36m) or per sequence (3dhp); None for other protocols."""
    field = {"h36m": "per_action", "3dhp": "per_sequence"}.get(report["protocol"])
    if field is None:
        return None
    got = {f"s_in {r['s_in']}": (r["all_frames"] if field == "per_action" else r)
           .get(field, {}) for r in report["results"]}
    return ("action" if field == "per_action" else "sequence"), got


def evaluation_figure(report: dict[str, Any], title: str = "") -> Figure:
    """The scores of an ``uplift evaluate`` report (``evaluate_sequences``): per s_in, all
    frames against key-frames (AW-MPJPE for Human3.6M, else MPJPE; mm) and, for Human3.6M
    / MPI-INF-3DHP, the all-frames MPJPE per action / sequence, one bar per s_in.

    Parameters
    ----------
    report : the report dict (``protocol``, ``results`` per s_in)
    title : the figure's title
    """
    groups = _per_group(report)
    wide = groups is not None and any(groups[1].values())
    fig = new_figure("the evaluation figure", figsize=(13 if wide else 6.5, 4.8))
    _stride_panel(fig.add_subplot(1, 3 if wide else 1, 1), report)
    if wide:
        what, per = groups
        names = list(dict.fromkeys(n for scores in per.values() for n in scores))
        ax = fig.add_subplot(1, 3, (2, 3))
        _bars(ax, names, {label: [scores.get(n, {}).get("mpjpe_mm", math.nan)
                                  for n in names] for label, scores in per.items()})
        ax.tick_params(axis="x", labelrotation=60, labelsize=7)
        ax.set(ylabel="MPJPE (mm)", title=f"MPJPE per {what}, all frames")
        ax.legend(fontsize=8)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return fig


def write_evaluation_figure(report: dict[str, Any], out: str | Path, title: str = "") -> Path:
    """Write ``evaluation_figure`` to `out` (a .png); returns the path. Raises VizMissing
    without matplotlib."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    evaluation_figure(report, title).savefig(out, dpi=100)
    return out
