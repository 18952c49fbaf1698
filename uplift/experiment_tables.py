"""Markdown lines of the experiment entries of an evaluation report
(``uplift.experiments``): the interpolation baseline beside the model's upsampling, the
adaptive input stride (scores against the share of 2D poses read, and stride timelines),
error against speed (``uplift.speed.speed_lines``) and the MPI-INF-3DHP breakdown per joint
group and activity. ``uplift.report.markdown_report`` appends them."""

from __future__ import annotations

import math
from typing import Any

from .speed import speed_lines


def _f(value: Any) -> str:
    return "–" if value is None or (isinstance(value, float) and not math.isfinite(value)) \
        else f"{value:.1f}"


def experiment_lines(report: dict[str, Any]) -> list[str]:
    """The lines of every experiment entry the report holds (none: an empty list)."""
    lines: list[str] = []
    if "interpolate" in report:
        lines += interpolation_lines(report)
    if "adaptive" in report:
        lines += adaptive_lines(report)
    if "speed" in report:
        lines += speed_lines(report["speed"])
    if "mpi_breakdown" in report:
        lines += breakdown_lines(report["mpi_breakdown"])
    return lines


def _score_columns(protocol: str, brief: bool = False) -> list[tuple[str, str]]:
    """(key, heading) of the scores a row shows for a protocol; `brief`: Human3.6M's
    action-wise ones only."""
    if protocol == "3dhp":
        return [("pck150_pct", "PCK (150 mm) ↑"), ("auc_0_150_pct", "AUC 0:5:150 ↑"),
                ("mpjpe_mm", "MPJPE (mm) ↓")]
    cols = [("mpjpe_mm", "MPJPE (mm) ↓"), ("p_mpjpe_mm", "P-MPJPE (mm) ↓")]
    if protocol == "h36m":
        aw = [("aw_mpjpe_mm", "AW-MPJPE (mm) ↓"), ("aw_p_mpjpe_mm", "AW-P-MPJPE (mm) ↓")]
        cols = aw if brief else aw + cols[:1]
    return cols


def interpolation_lines(report: dict[str, Any]) -> list[str]:
    """Per s_in and score: the model's upsampling against the key-frame predictions
    interpolated (s_out = s_in), on key-frames and all frames (3dhp: all frames)."""
    entry, protocol = report["interpolate"], report["protocol"]
    own = {r["s_in"]: r for r in report["results"]}
    sets = [("all_frames", "all")] if protocol == "3dhp" else \
        [("key_frames", "key"), ("all_frames", "all")]
    head, rule = ["s_in"], 1
    for _, name in _score_columns(protocol, brief=True):
        for _, frames in sets:
            head += [f"{name}, {frames}: model", f"{frames}: interpolated"]
            rule += 2
    lines = ["", "## Interpolation baseline (s_out = s_in) beside the model's upsampling", "",
             f"Interpolated: {entry['what']}.", "", "| " + " | ".join(head) + " |",
             "|---" * rule + "|"]
    for r in entry["results"]:
        cells = [str(r["s_in"])]
        for key, _ in _score_columns(protocol, brief=True):
            for block, _ in sets:
                cells += [_f(own.get(r["s_in"], {}).get(block, {}).get(key)),
                          _f(r.get(block, {}).get(key))]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def adaptive_lines(report: dict[str, Any]) -> list[str]:
    """The adaptive table (fixed strides, then each setting: 2D poses read, their share,
    the scores on all frames) and the stride timelines of the clips the report keeps."""
    entry, cols = report["adaptive"], _score_columns(report["protocol"])
    lines = ["", "## Adaptive input stride: scores against the share of 2D poses read", "",
             f"{entry['what']}; {entry['frames']} frames.", "",
             "| setting | 2D poses read | share read (%) | " + " | ".join(n for _, n in cols)
             + " | clips switched |", "|---" * (len(cols) + 4) + "|"]
    for r in entry["fixed"]:
        lines.append(f"| fixed s_in = {r['s_in']} | {r['frames_read']} | "
                     f"{r['share_read_pct']:.1f} | "
                     + " | ".join(_f(r.get(k)) for k, _ in cols) + " | – |")
    for r in entry["settings"]:
        switched = sum(1 for s in r["sequences"] if s["switches_to_short"])
        lines.append(f"| {r['label']} | {r['frames_read']} | {r['share_read_pct']:.1f} | "
                     + " | ".join(_f(r.get(k)) for k, _ in cols)
                     + f" | {switched} of {len(r['sequences'])} |")
    if entry["timelines"]:
        lines += ["", f"Stride timelines, {entry['timelines'][0]['label']} (frames of the "
                  "model's clock start-stop: stride):", "", "| clip | timeline |", "|---|---|"]
        for t in entry["timelines"]:
            runs = ", ".join(f"{a}-{b}: {s}" for a, b, s in t["runs"])
            lines.append(f"| {t['name']} | {runs} |")
    return lines


def breakdown_lines(entry: dict[str, Any]) -> list[str]:
    """Per s_in, PCK and AUC (0:5:150 mm) per joint group, in total and per body part,
    rows the sequences, the activities and all frames (the dataset script's
    sequence-wise and activity-wise tables)."""
    lines = ["", "## MPI-INF-3DHP per joint group and per activity", "", entry["what"] + "."]
    for r in entry["results"]:
        rows = list(r["per_sequence"].items()) + list(r.get("per_activity", {}).items())
        rows.append(("All", r["all"]))
        groups, parts = list(r["all"]["groups"]), list(r["all"]["parts"])
        for key, title in (("pck150_pct", "PCK (150 mm, %) ↑"),
                           ("auc_0_150_pct", "AUC (0:5:150 mm, %) ↑")):
            lines += ["", f"s_in = {r['s_in']}, {title}:", "",
                      "| | frames | MPJPE (mm) | " + " | ".join(groups + ["Total"] + parts)
                      + " |", "|---" * (len(groups) + len(parts) + 4) + "|"]
            for name, v in rows:
                cells = [v["groups"][g][key] for g in groups] + [v["total"][key]] + \
                    [v["parts"][p][key] for p in parts]
                lines.append(f"| {name} | {v['frames']} | {_f(v['mpjpe_mm'])} | "
                             + " | ".join(_f(c) for c in cells) + " |")
    return lines
