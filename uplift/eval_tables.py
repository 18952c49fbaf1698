"""The per-action x per-stride tables of an evaluation report (Human3.6M): one row per
action, one column per s_in and frame set (all frames, key-frames), the action-wise
average (AW) last; Markdown lines for ``uplift.report.markdown_report``."""

from __future__ import annotations

from typing import Any

#: the scores tabulated, with their table titles
ACTION_STRIDE_METRICS = {"mpjpe_mm": "MPJPE (mm) ↓", "p_mpjpe_mm": "P-MPJPE (mm) ↓"}
FRAME_SETS = {"all_frames": "all", "key_frames": "key"}


def _cell(value: Any) -> str:
    return "–" if value is None or value != value else f"{value:.1f}"


def action_stride_lines(report: dict[str, Any]) -> list[str]:
    """Markdown lines of one table per score of ``ACTION_STRIDE_METRICS``: rows the actions
    of the report's ``per_action`` scores (in their order: the paper's, others after), columns
    ``s_in = S, all`` / ``s_in = S, key`` for every s_in; the last row ``AW`` holds the
    ``aw_*`` means. Empty for reports without actions (protocols other than h36m).

    Parameters
    ----------
    report : an ``evaluate_sequences`` report (``results``: per s_in ``all_frames`` and
        ``key_frames`` with ``per_action`` and ``aw_*``)
    """
    results = report.get("results", [])
    if report.get("protocol") != "h36m" or not results:
        return []
    columns = [(r, fs) for r in results for fs in FRAME_SETS if fs in r]
    # per_action is in the paper's order already (``scores.summarise``)
    actions = list(dict.fromkeys(a for r, fs in columns for a in r[fs].get("per_action", {})))
    if not actions:
        return []
    head = "| action | " + " | ".join(f"s_in = {r['s_in']}, {FRAME_SETS[fs]}"
                                      for r, fs in columns) + " |"
    rule = "|---" * (len(columns) + 1) + "|"
    lines: list[str] = []
    for key, name in ACTION_STRIDE_METRICS.items():
        lines += ["", f"{name} per action and s_in (all frames and key-frames only):", "",
                  head, rule]
        for a in actions:
            cells = [_cell(r[fs].get("per_action", {}).get(a, {}).get(key))
                     for r, fs in columns]
            lines.append(f"| {a} | " + " | ".join(cells) + " |")
        lines.append("| AW | " + " | ".join(_cell(r[fs].get(f"aw_{key}"))
                                            for r, fs in columns) + " |")
    return lines
