"""The HTML page of ``mocap-pipeline report CORPUS --out DIR``: ``DIR/index.html`` with
its PNGs beside it (``DIR/figures/``, ``DIR/previews/``), relative links only, so the
folder can be copied or served as it is.

The page shows the totals, the per-split and per-subset tables (``tables.corpus_tables``,
the numbers ``mocap-pipeline inspect`` prints), the inputs that gave no clips grouped by
reason, the figures (``figures.write_figures``), percentiles of the statistics and PNG
previews of a few clips sampled deterministically (``preview.sample_clip_ids``). A world
corpus's page says what the corpus is (no stored views, the rig views are drawn from) and
shows the figures, percentiles and padding of ``world`` and 3D previews (no 2D).
"""

from __future__ import annotations

import html
import re
import shlex
from pathlib import Path
from typing import TYPE_CHECKING
from urllib.parse import quote

from ..shards import SYNTHETIC_NOTICE
from .figures import write_figures
from .preview import load_clips, sample_clip_ids, write_preview
from .stats import CorpusSample, collect, corpus_statistics
from .tables import corpus_tables, read_manifest, skip_reasons

if TYPE_CHECKING:
    from .world import WorldSample

#: clips previewed on the page unless told otherwise
PREVIEW_CLIPS = 4
#: files listed per skip reason (the rest are counted)
FILES_PER_REASON = 8

_CSS = """
body { font-family: sans-serif; margin: 1.5em auto; max-width: 1150px; color: #222; }
h1 { font-size: 1.5em; } h2 { border-bottom: 1px solid #ccc; margin-top: 1.6em; }
.notice { background: #fff3cd; border: 1px solid #e0b400; padding: 0.5em 0.8em; }
.warning { background: #fde2e1; border: 1px solid #c0392b; padding: 0.5em 0.8em; }
table { border-collapse: collapse; margin: 0.5em 0 1em; }
th, td { border: 1px solid #ccc; padding: 0.25em 0.6em; text-align: left; }
td.num, th.num { text-align: right; font-variant-numeric: tabular-nums; }
.tables { display: flex; gap: 2em; flex-wrap: wrap; align-items: flex-start; }
figure { margin: 1em 0; } figure img { max-width: 100%; border: 1px solid #ddd; }
figcaption { color: #555; font-size: 0.9em; max-width: 60em; }
.empty { font-size: 1.3em; color: #a00; font-weight: bold; }
code { background: #f3f3f3; padding: 0 0.2em; }
"""

_FIGURES = {
    "image": "Where the root joint (left) and all joints (right) of every frame fall in "
             "the image, as fractions of the image width and height (v down, as in the "
             "image); the dashed square is the image border. Subjects should spread over "
             "the views and stay inside them.",
    "depth_size": "Root joint depth from the camera (metres) and the 2D pose box height "
                  "as a fraction of the image height, one count per frame.",
    "cameras": "Frames per camera of the rig (counts on the bars).",
    "yaw_splits": "Placement yaw: the turn of each clip about the world's up axis before "
                  "it is placed in front of a camera (drawn uniformly, so the bins should "
                  "be even up to noise), clips per bin; and frames per split.",
    "lengths": "Sequence durations (seconds), with the spans of the N = 81 and N = 351 "
               "training windows; and the root joint's height above the floor (world z, "
               "metres), one count per frame.",
    "paths": "Every sequence's root path seen from above (metres, equal scale; dots mark "
             "the starts), and per sequence the root's travel on the floor against the "
             "extent of its path (x-y box diagonal, metres): what one view would have to "
             "hold.",
    "splits": "Frames per split.",
}


def _e(value: object) -> str:
    return html.escape(str(value), quote=True)


def _table(table_id: str, header: list[str], rows: list[list[object]],
           numeric: set[int]) -> str:
    def cell(tag: str, i: int, value: object) -> str:
        cls = ' class="num"' if i in numeric else ""
        return f"<{tag}{cls}>{_e(value)}</{tag}>"

    head = "".join(cell("th", i, h) for i, h in enumerate(header))
    body = "\n".join("<tr>" + "".join(cell("td", i, v) for i, v in enumerate(row)) + "</tr>"
                     for row in rows)
    return f'<table id="{table_id}">\n<tr>{head}</tr>\n{body}\n</table>'


def preview_name(index: int, clip_id: str) -> str:
    """File name of the index-th sampled clip's preview: the number keeps names unique,
    the clip id with characters other than letters, digits, ``.``, ``_``, ``-`` replaced
    by ``_`` (cut at 80 characters) keeps them readable."""
    return f"{index:02d}-{re.sub(r'[^A-Za-z0-9._-]+', '_', clip_id)[:80]}.png"


def write_html_report(folder: str | Path, out_dir: str | Path,
                      previews: int = PREVIEW_CLIPS, *, stats: dict | None = None,
                      sample: CorpusSample | WorldSample | None = None) -> Path:
    """Write ``out_dir/index.html`` and its PNGs for the corpus in ``folder``; returns the
    page's path. previews: how many sampled clips get a preview. An empty corpus (no
    clips) gets a page that says so, with the tables and skip reasons but no figures.
    stats: the folder's ``corpus_statistics``, when the caller has them already; sample:
    its ``collect``, likewise (the shards are then not read again).
    Raises VizMissing without matplotlib (unless the corpus is empty)."""
    folder, out_dir = Path(folder), Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    manifest = read_manifest(folder)
    tables = corpus_tables(folder, manifest)
    sample = collect(folder) if sample is None else sample
    world = not isinstance(sample, CorpusSample)
    parts = [f"<h1>Corpus report: {_e(folder)}</h1>"]
    if manifest.get("synthetic_body_models") is True:  # where people look, before any figure
        parts.append(f'<p class="notice" id="synthetic"><strong>This corpus was '
                     f"{_e(SYNTHETIC_NOTICE)}.</strong></p>")
    parts.append(_summary(tables))
    if sample.num_clips:
        stats = corpus_statistics(folder, sample) if stats is None else stats
        parts.append(_warnings(stats))
    if world:
        rig = tables["rig"]
        parts.append('<p id="world">A world corpus: every resampled sequence stored once, '
                     "whole, in the world frame (z up, metres), with no stored views. Views "
                     f"are drawn at training time from the rig {_e(rig['name'])} "
                     f"({rig['cameras']} cameras), so there are no image, depth or camera "
                     "figures and no 2D previews.</p>")
    if not sample.num_clips:
        parts.append('<p class="empty" id="empty">Empty corpus: no clips, so no figures '
                     'and no previews.</p>')
    parts += [_tables(tables), _skips(manifest)]
    if sample.num_clips:
        figures = write_figures(sample, out_dir / "figures")
        parts.append("<h2>Figures</h2>")
        for key, path in figures.items():
            src = quote(path.relative_to(out_dir).as_posix())
            parts.append(f'<figure id="figure-{key}"><img src="{src}" alt="{_e(key)}">'
                         f"<figcaption>{_e(_FIGURES[key])}</figcaption></figure>")
        parts += [_world_percentiles(stats) if world else _percentiles(stats), _padding(stats)]
        if world and "fresh_views" in stats:
            parts.append(_fresh_views(stats["fresh_views"]))
        parts.append(_previews(folder, out_dir, sample_clip_ids(sample.clip_id, previews),
                               world))
    page = out_dir / "index.html"
    page.write_text("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
                    f"<title>Corpus report: {_e(folder.name)}</title>"
                    f"<style>{_CSS}</style></head>\n<body>\n" + "\n".join(parts)
                    + "\n</body></html>\n", encoding="utf-8")
    return page


def _warnings(stats: dict) -> str:
    """The statistics' warnings (``stats["warnings"]``), where people look first; nothing
    when there are none."""
    lines = stats.get("warnings") or []
    if not lines:
        return ""
    items = "".join(f"<li>{_e(line)}</li>" for line in lines)
    return (f'<div class="warning" id="warnings"><strong>Implausible statistics:</strong>'
            f"<ul>{items}</ul></div>")


def _summary(t: dict) -> str:
    tot = t["totals"]
    unit = "sequences" if t["kind"] == "world" else "clips"
    return (f'<p id="summary">{t["shards"]} shards, {tot["clips"]} {unit}, '
            f'{tot["frames"]} frames ({t["hours"]:.3f} h at {t["fps"]:g} Hz), joint set '
            f'{_e(t["joint_set"])}, {tot["inputs_ok"]}/{tot["inputs"]} inputs ok, '
            f'{tot["inputs_skipped"]} skipped.</p>')


def _tables(t: dict) -> str:
    splits = [[name, s["inputs"], s["clips"], s["frames"]]
              for name, s in t["totals"]["per_split"].items()]
    subsets = [[name, s["inputs"], s["skipped"], s["clips"], s["frames"]]
               for name, s in t["per_subset"].items()]
    return ('<div class="tables"><div><h2>Per split</h2>'
            + _table("per-split", ["split", "inputs", "clips", "frames"], splits, {1, 2, 3})
            + "</div><div><h2>Per subset</h2>"
            + _table("per-subset", ["subset", "inputs", "skipped", "clips", "frames"],
                     subsets, {1, 2, 3, 4})
            + "</div></div>")


def _skips(manifest: dict) -> str:
    groups = skip_reasons(manifest)
    if not groups:
        return '<h2>Skipped inputs</h2><p id="no-skips">No input was skipped.</p>'
    rows = []
    for g in groups:
        files = g["relpaths"][:FILES_PER_REASON]
        more = len(g["relpaths"]) - len(files)
        rows.append([g["count"], g["status"], g["reason"],
                     "; ".join(files) + (f"; and {more} more" if more else "")])
    total = sum(g["count"] for g in groups)
    return (f"<h2>Skipped inputs ({total})</h2>"
            + _table("skip-reasons", ["inputs", "status", "reason", "files"], rows, {0}))


def _percentiles(stats: dict) -> str:
    rows = []
    for key, label in (("root_depth_m", "root depth (m)"), ("root_u", "root u / width"),
                       ("root_v", "root v / height"), ("bbox_area", "2D box area / image")):
        rows.append([label] + [f"{v:.3f}" for v in stats[key].values()])
    header = ["per frame"] + list(stats["root_depth_m"])
    return ("<h2>Percentiles</h2>"
            + _table("percentiles", header, rows, set(range(1, len(header)))))


def _world_percentiles(stats: dict) -> str:
    rows = [[label] + [f"{v:.3f}" for v in stats[key].values()]
            for key, label in (("sequence_seconds", "sequence length (s)"),
                               ("root_height_m", "root height, per frame (m)"),
                               ("root_travel_m", "root travel on the floor (m)"),
                               ("root_extent_m", "root path extent, x-y (m)"))]
    header = ["per sequence"] + list(stats["sequence_seconds"])
    return ("<h2>Percentiles</h2>"
            + _table("percentiles", header, rows, set(range(1, len(header)))))


def _padding(stats: dict) -> str:
    """Edge padding of training windows and, for view corpora, root depths against the
    rig's range."""
    rows = [[n, p["windows"], f"{100 * p['clip_cuts']:.1f} %",
             f"{100 * p['sequence_ends']:.1f} %"] for n, p in stats["window_padding"].items()]
    table = _table("window-padding", ["window N", "windows", "padding at clip cuts",
                                      "padding beyond sequence ends"], rows, {0, 1, 2, 3})
    if "root_depth_vs_rig" not in stats:  # a world corpus: whole sequences, no views
        return ("<h2>Window padding</h2><p>Share of the frames of every training window "
                "(centre on each frame) that are edge padding. Every sequence is stored "
                "whole, so nothing pads at cuts: only the sequences' own ends do.</p>" + table)
    depth = [[("the rig's own" if name == "rig" else "configured"),
              f"{d['range_m'][0]:.2f}-{d['range_m'][1]:.2f}",
              *(f"{100 * d[k]:.1f} %" for k in ("below", "inside", "above"))]
             for name, d in stats["root_depth_vs_rig"].items() if "range_m" in d]
    depths = _table("root-depth-ranges", ["range", "m", "below", "inside", "above"], depth,
                    {2, 3, 4})
    return ("<h2>Window padding and root depth</h2><p>Share of the frames of every training "
            "window (centre on each clip frame) that are edge padding: where a placement cut "
            "the sequence, and beyond the source sequence's own ends.</p>" + table + depths)


def _fresh_views(fresh: dict) -> str:
    """The views training draws (``loader.view_sample``): per rule, the windows the in_view
    rule could not place, root depths against the rig's own range, joints off the image."""
    lo, hi = fresh["rig_range_m"]
    rows = []
    for rule, r in fresh["rules"].items():
        d = r["root_depth"]
        rows.append([rule, f"{100 * r['unplaced_share']:.1f} %",
                     *(f"{100 * d[k]:.1f} %" for k in ("below", "inside", "above")),
                     *(f"{d['percentiles_m'][q]:.2f}" for q in (5, 50, 95)),
                     f"{100 * r['joints_off_image_share']:.2f} %"])
    header = ["rule", "unplaced windows", "root depth below", "inside", "above",
              "p5 (m)", "p50 (m)", "p95 (m)", "2D joints off the image"]
    return ("<h2>Views drawn at training time</h2>"
            f"<p>A view drawn for each of {fresh['windows']:,} training windows of "
            f"N = {fresh['frames']} frames (evenly spread, pass 0, seed 0) by each rule of "
            "<code>uplift train</code> (<code>view_rule</code>): <code>in_view</code> places "
            "the window so every joint is in the image (a window no candidate fits takes the "
            "least-violating one and counts as unplaced); <code>authors</code> projects the "
            "world joints through a rig camera as they are. Root depths of the centre frames "
            f"against the rig's own range {lo:.2f}-{hi:.2f} m; off-image joints among the "
            "key-frame 2D inputs.</p>"
            + _table("fresh-views", header, rows, set(range(1, len(header)))))


def _previews(folder: Path, out_dir: Path, ids: list[str], world: bool = False) -> str:
    views = load_clips(folder, ids)
    what = ("the 3D skeleton in the world frame, metres, z up (top), and the root's path "
            "seen from above with the sampled frames marked (bottom)" if world else
            "the 2D skeleton in the whole image, the image border drawn (top), the 2D "
            "skeleton zoomed to the pose (middle) and the 3D skeleton in the camera frame, "
            "metres (bottom)")
    parts = [f'<h2>Sampled clips ({len(ids)})</h2><p>Clips spread evenly over the sorted '
             f"clip ids. Per sampled frame: {what}; the subject's left side blue, right side "
             "red. Click a preview for the full-size PNG; the command under it writes an "
             "animation.</p>"]
    for k, clip_id in enumerate(ids):
        path = write_preview(views[clip_id], out_dir / "previews" / preview_name(k, clip_id))
        src = quote(path.relative_to(out_dir).as_posix())
        parts.append(f'<figure class="preview"><a href="{src}"><img src="{src}" '
                     f'alt="preview of {_e(clip_id)}"></a>'
                     f"<figcaption>{_e(clip_id)}<br><code>mocap-pipeline preview "
                     f"{_e(shlex.quote(str(folder)))} --clip {_e(shlex.quote(clip_id))} "
                     "--out clip.gif</code></figcaption></figure>")
    return "\n".join(parts)
