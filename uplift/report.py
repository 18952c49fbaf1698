"""Evaluation reports: the JSON of scores and a Markdown table in the paper's layout."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from mocap_pipeline.files import write_atomic

from .eval_tables import action_stride_lines
from .experiment_tables import experiment_lines

_POSE_METRICS = ("mpjpe_mm", "n_mpjpe_mm", "p_mpjpe_mm")
#: the 15 Human3.6M actions in the paper's column order
H36M_ACTIONS = ("Directions", "Discussion", "Eating", "Greeting", "Phoning", "Photo",
                "Posing", "Purchases", "Sitting", "SittingDown", "Smoking", "Waiting",
                "WalkDog", "Walking", "WalkTogether")
#: the paper's column heads for them
H36M_SHORT = ("Dir.", "Disc.", "Eat", "Greet", "Phone", "Photo", "Pose", "Pur.", "Sit",
              "SitD.", "Smoke", "Wait", "WalkD.", "Walk", "WalkT.")

def _fmt(v: Any) -> str:
    return "–" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.1f}"


def _triple(block: dict, prefix: str = "") -> str:
    return " / ".join(_fmt(block.get(f"{prefix}{k}")) for k in _POSE_METRICS)


def markdown_report(report: dict[str, Any], title: str = "Evaluation") -> str:
    """The paper's tables: Human3.6M per action (Table 1: MPJPE and P-MPJPE over the 15
    actions and their average) for each s_in and key-frames vs all frames (Table 3);
    MPI-INF-3DHP PCK / AUC / MPJPE (Table 2) and per sequence; other corpora frame-wise;
    then the experiment entries the report holds (``uplift.experiment_tables``)."""
    lines = [f"# {title}", ""]
    meta = {k: report.get(k) for k in ("checkpoint", "corpus", "split", "protocol", "frames",
                                       "out_stride", "flip_average", "model_fps", "clips")}
    lines += [", ".join(f"{k}: {v}" for k, v in meta.items() if v is not None), ""]
    if report.get("notice"):
        lines += [f"**Note: {report['notice']}**", ""]
    if report.get("refinement"):
        lines += [f"Refinement: {report['refinement']}", ""]
    protocol = report["protocol"]
    if protocol == "3dhp":
        lines += ["| s_in | PCK (150 mm) ↑ | AUC 0:5:150 mm ↑ | AUC 5:5:150 mm ↑ | MPJPE (mm) ↓ |",
                  "|---|---|---|---|---|"]
        for r in report["results"]:
            a = r["all_frames"]
            lines.append(f"| {r['s_in']} | {_fmt(a['pck150_pct'])} | {_fmt(a['auc_0_150_pct'])}"
                         f" | {_fmt(a['auc_5_150_pct'])} | {_fmt(a['mpjpe_mm'])} |")
        for r in report["results"]:
            lines += ["", f"Per sequence, s_in = {r['s_in']} (PCK / AUC 0:5:150 / AUC 5:5:150 "
                      "/ MPJPE):", "", "| sequence | frames | PCK | AUC 0-150 | AUC 5-150 | "
                      "MPJPE |", "|---|---|---|---|---|---|"]
            for name, v in r["per_sequence"].items():
                lines.append(f"| {name} | {v['frames']} | {_fmt(v['pck150_pct'])} | "
                             f"{_fmt(v['auc_0_150_pct'])} | {_fmt(v['auc_5_150_pct'])} | "
                             f"{_fmt(v['mpjpe_mm'])} |")
        lines += ["", "PCK / AUC joints: " + ", ".join(report["results"][0]["pck_joints"])
                  if report["results"] else ""]
        return "\n".join(lines + experiment_lines(report)) + "\n"
    aw = "aw_" if protocol == "h36m" else ""
    label = "action-wise (AW)" if aw else "frame-wise"
    lines += [f"MPJPE / N-MPJPE / P-MPJPE (mm), {label}:", "",
              "| s_in | Key-frames | All frames | All frames, frame-wise |", "|---|---|---|---|"]
    for r in report["results"]:
        lines.append(f"| {r['s_in']} | {_triple(r['key_frames'], aw)} | "
                     f"{_triple(r['all_frames'], aw)} | {_triple(r['all_frames'])} |")
    if protocol == "h36m":
        head = "| | " + " | ".join(H36M_SHORT) + " | Avg |"
        rule = "|---" * (len(H36M_SHORT) + 2) + "|"
        for frames in ("all_frames", "key_frames"):
            for r in report["results"]:
                per = r[frames].get("per_action", {})
                lines += ["", f"s_in = {r['s_in']}, {frames.replace('_', ' ')}:", "", head,
                          rule]
                for key, name in (("mpjpe_mm", "MPJPE (mm) ↓"), ("p_mpjpe_mm", "P-MPJPE (mm) ↓"),
                                  ("n_mpjpe_mm", "N-MPJPE (mm) ↓")):
                    cells = [_fmt(per.get(a, {}).get(key)) for a in H36M_ACTIONS]
                    lines.append(f"| {name} | " + " | ".join(cells) +
                                 f" | {_fmt(r[frames].get('aw_' + key))} |")
                other = [a for a in per if a not in H36M_ACTIONS]
                if other:
                    lines.append(f"\nnot Human3.6M action names (in Avg): {', '.join(other)}")
        lines += action_stride_lines(report)
    return "\n".join(lines + experiment_lines(report)) + "\n"


def write_report(report: dict[str, Any], out: str | Path, title: str = "Evaluation"
                 ) -> tuple[Path, Path]:
    """Write ``<out>.json`` and ``<out>.md`` (`out` without suffix); returns both paths."""
    out = Path(out)
    js, md = out.with_suffix(".json"), out.with_suffix(".md")
    text = json.dumps(report, indent=2, allow_nan=True) + "\n"
    write_atomic(js, lambda tmp: tmp.write_text(text))
    table = markdown_report(report, title)
    write_atomic(md, lambda tmp: tmp.write_text(table))
    return js, md
