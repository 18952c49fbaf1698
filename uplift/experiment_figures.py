"""Figures of the experiment entries of an evaluation report (``uplift.experiments``;
matplotlib ``Figure`` objects, no pyplot), written beside ``<out>.png`` by
``write_experiment_figures`` and shown on the report page:

- ``<out>_adaptive.png``: MPJPE against the share of 2D poses read, fixed strides joined
  by a line, each adaptive setting a labelled point (the paper's trade-off).
- ``<out>_timelines.png``: per clip, the per-frame MPJPE of the long and short fixed
  strides and of the adaptive setting, the velocity of the long-stride estimates against
  the threshold, the short-stride sections shaded (the paper's WalkDog figure).
- ``<out>_speed.png``: MPJPE per ground-truth velocity interval for each series, the
  velocity CDF on a second axis (the paper's error-against-speed figure).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from mocap_pipeline.report.viz import new_figure

if TYPE_CHECKING:
    from matplotlib.figure import Figure


def _score_key(report: dict[str, Any]) -> tuple[str, str]:
    """(key, name) of the score drawn: AW-MPJPE for Human3.6M, else MPJPE."""
    return ("aw_mpjpe_mm", "AW-MPJPE") if report["protocol"] == "h36m" else \
        ("mpjpe_mm", "MPJPE")


def adaptive_figure(report: dict[str, Any], title: str = "") -> Figure:
    """MPJPE (AW-MPJPE for Human3.6M, mm) against the share of 2D poses read (%), of the
    report's ``adaptive`` entry."""
    entry = report["adaptive"]
    key, name = _score_key(report)
    fig = new_figure("the adaptive-stride figure", figsize=(7.5, 5.0))
    ax = fig.add_subplot(1, 1, 1)
    fixed = sorted(entry["fixed"], key=lambda r: r["share_read_pct"])
    ax.plot([r["share_read_pct"] for r in fixed], [r.get(key, math.nan) for r in fixed],
            "o-", color="#555555", label="fixed s_in")
    for r in fixed:
        ax.annotate(f"s_in = {r['s_in']}", (r["share_read_pct"], r.get(key, math.nan)),
                    textcoords="offset points", xytext=(5, 5), fontsize=8)
    for k, r in enumerate(entry["settings"]):
        ax.plot([r["share_read_pct"]], [r.get(key, math.nan)], "D", color=f"C{k}",
                markersize=7, label=r["label"])
    ax.set(xlabel="2D poses read (% of frames)", ylabel=f"{name}, all frames (mm)",
           title=title or f"{name} against the share of 2D poses read")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def timeline_figure(report: dict[str, Any], title: str = "") -> Figure:
    """One row per clip of the ``adaptive`` entry's ``timelines``: per-frame MPJPE (mm)
    of the fixed strides and the adaptive setting against time (s), the long-stride
    estimates' velocity (m/s, second axis) with the threshold, short-stride runs
    shaded."""
    rows = report["adaptive"]["timelines"]
    fig = new_figure("the stride timelines", figsize=(11, 2.4 * max(len(rows), 1) + 0.6))
    for i, t in enumerate(rows):
        ax = fig.add_subplot(max(len(rows), 1), 1, i + 1)
        for k, (label, err) in enumerate(t["mpjpe_mm"].items()):
            ax.plot(np.arange(len(err)) / t["fps"], err, color=f"C{k}", linewidth=1.1,
                    label=label)
        for a, b, _ in (r for r in t["runs"] if r[2] == t["short_stride"]):
            ax.axvspan(a / t["model_fps"], b / t["model_fps"], color="#d62728", alpha=0.12,
                       linewidth=0)
        ax.set_ylabel("MPJPE (mm)")
        ax.set_title(f"{t['name']}: {t['label']}", fontsize=9)
        speed = ax.twinx()
        v = np.asarray(t["velocity_m_s"], dtype=np.float64)
        speed.plot(np.arange(len(v)) / t["model_fps"], v, color="#d62728", linewidth=0.8,
                   alpha=0.8, label="velocity of the estimates")
        speed.axhline(t["threshold_m_s"], color="#d62728", linestyle="--", linewidth=0.8)
        speed.set_ylabel("v_t (m/s)", color="#d62728")
        if i == 0:
            ax.legend(fontsize=7, loc="upper left")
        if i == len(rows) - 1:
            ax.set_xlabel("time (s); shaded: short stride")
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return fig


def speed_figure(report: dict[str, Any], title: str = "") -> Figure:
    """MPJPE (mm) per ground-truth velocity interval for each series of the ``speed``
    entry, and the velocity CDF (%) on a second axis."""
    entry = report["speed"]
    edges = np.asarray(entry["edges_m_s"], dtype=np.float64)
    mid = (edges[:-1] + edges[1:]) / 2
    fig = new_figure("the error-against-speed figure", figsize=(8.5, 5.0))
    ax = fig.add_subplot(1, 1, 1)
    for k, (label, values) in enumerate(entry["mpjpe_mm"].items()):
        style = "--" if "interpolated" in label else ":" if "adaptive" in label else "-"
        ax.plot(mid, values, marker="o", linestyle=style, color=f"C{k}", markersize=3,
                label=label)
    cdf = ax.twinx()
    cdf.plot(mid, entry["cdf_pct"], color="#555555", linestyle="--", label="CDF")
    cdf.set(ylabel="CDF of the velocities (%)", ylim=(0, 101))
    ax.set(xlabel=f"ground-truth relative pose velocity v_t (m/s; intervals of "
                  f"{entry['bin_width_m_s']:g})", ylabel="MPJPE (mm)",
           title=title or "MPJPE against the ground-truth pose velocity")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="upper left")
    cdf.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    return fig


def write_experiment_figures(report: dict[str, Any], out: str | Path
                             ) -> list[tuple[Path, str]]:
    """Write the figures of the experiment entries the report holds beside `out` (the
    report path without suffix: ``<out>_adaptive.png``, ``<out>_timelines.png``,
    ``<out>_speed.png``); returns (path, caption) of each. Raises VizMissing without
    matplotlib."""
    out = Path(out)
    made = []
    drawn = []
    if "adaptive" in report:
        drawn.append(("adaptive", adaptive_figure(report),
                      "scores against the share of 2D poses read: fixed strides and "
                      "adaptive settings"))
        if report["adaptive"]["timelines"]:
            drawn.append(("timelines", timeline_figure(report),
                          "stride timelines: per-frame MPJPE, the estimates' velocity and "
                          "the threshold, short-stride sections shaded"))
    if "speed" in report and report["speed"]["frames"]:
        drawn.append(("speed", speed_figure(report),
                      "MPJPE against the ground-truth relative pose velocity, with its CDF"))
    for suffix, fig, caption in drawn:
        path = out.with_name(f"{out.name}_{suffix}.png")
        path.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, dpi=100)
        made.append((path, caption))
    return made
