"""What a person looks at: the report page (report --out), its figures and tables, and clip
previews (preview); also the report without matplotlib and on an empty corpus.

The browser test runs Debian's Chromium headless when /usr/bin/chromium exists; elsewhere
it is skipped, saying so, unless MOCAP_PIPELINE_REQUIRE_BROWSER is set (``.ci/run``
installs Chromium and sets it), where a missing browser fails it.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest

from mocap_pipeline.cameras import load_rig
from mocap_pipeline.cli import main
from mocap_pipeline.report import (
    clip_ids,
    collect,
    corpus_statistics,
    load_clips,
    sample_clip_ids,
    skip_reasons,
)
from tests.helpers import chromium_or_skip, run_chromium

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


class PageParser(HTMLParser):
    """Images, links, element ids and the cells of every table (by table id)."""

    def __init__(self) -> None:
        super().__init__()
        self.images: list[str] = []
        self.links: list[str] = []
        self.ids: set[str] = set()
        self.tables: dict[str, list[list[str]]] = {}
        self._table: str | None = None
        self._cell: list[str] | None = None

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if "id" in a:
            self.ids.add(a["id"])
        if tag == "img":
            self.images.append(a["src"])
        elif tag == "a" and "href" in a:
            self.links.append(a["href"])
        elif tag == "table":
            self._table = a.get("id", "")
            self.tables[self._table] = []
        elif tag == "tr" and self._table is not None:
            self.tables[self._table].append([])
        elif tag in ("td", "th") and self._table is not None:
            self._cell = []

    def handle_endtag(self, tag):
        if tag in ("td", "th") and self._cell is not None:
            self.tables[self._table][-1].append("".join(self._cell).strip())
            self._cell = None
        elif tag == "table":
            self._table = None

    def handle_data(self, data):
        if self._cell is not None:
            self._cell.append(data)


def parse(page: Path) -> PageParser:
    p = PageParser()
    p.feed(page.read_text(encoding="utf-8"))
    return p


def rgb(path: Path) -> np.ndarray:
    from PIL import Image

    with Image.open(path) as im:
        return np.asarray(im.convert("RGB"), dtype=np.int16)


def near(image: np.ndarray, colour: str, tol: int = 40) -> int:
    """Pixels within tol (per channel) of a #rrggbb colour."""
    want = np.array([int(colour[i:i + 2], 16) for i in (1, 3, 5)])
    return int(np.all(np.abs(image - want) <= tol, axis=-1).sum())


@pytest.fixture(scope="module")
def viz():
    return pytest.importorskip("matplotlib")


@pytest.fixture(scope="module")
def page(viz, parquet_corpus, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("page")
    assert main(["report", str(parquet_corpus[0]), "--out", str(out), "--previews", "2"]) == 0
    return out / "index.html"


@pytest.fixture(scope="module")
def some_clip(parquet_corpus) -> str:
    return sample_clip_ids(clip_ids(parquet_corpus[0]), 3)[1]


# ------------------------------------------------------------------------- the page


def test_page_images_exist_and_are_pngs(page):
    p = parse(page)
    figures = {f"figure-{k}" for k in ("image", "depth_size", "cameras", "yaw_splits")}
    assert figures <= p.ids
    assert len(p.images) == len(figures) + 2          # the figures and 2 previews
    for src in p.images + p.links:
        assert not src.startswith(("/", "file:", "http")), src     # relative: copyable
        path = page.parent / src
        assert path.is_file(), src
        assert path.read_bytes()[:8] == PNG_MAGIC, src
    previews = [src for src in p.images if src.startswith("previews/")]
    assert len(previews) == 2 and set(previews) <= set(p.links)   # linked full size


@pytest.fixture(scope="module")
def by_hand(parquet_corpus) -> dict:
    """Numbers of the parquet corpus counted from its shards read with pyarrow alone (and
    the manifest's input list for what the shards cannot know: skipped inputs, sequence
    lengths): clips and frames per split and per subset, the distinct inputs with clips per
    split, every frame's root depth and root u / width, and each clip's frame range in its
    sequence at 50 Hz (for the padding loops)."""
    import pyarrow.parquet as pq

    folder = parquet_corpus[0]
    manifest = json.loads((folder / "manifest.json").read_text())
    length = {i["relpath"]: math.floor((i["source_frames"] - 1) / round(i["source_fps"])
                                       * 50 + 1e-9) + 1
              for i in manifest["inputs"] if i["status"] == "ok"}
    split_counts: dict[str, list] = {}
    subset_counts: dict[str, list] = {}
    clips, depth, root_u = [], [], []
    files = sorted(folder.glob("shard-*.parquet"))
    for path in files:
        for r in pq.read_table(path).to_pylist():
            frames = len(r["joints_3d_camera"])
            entry = split_counts.setdefault(r["split"], [set(), 0, 0])
            entry[0].add(r["relpath"])
            entry[1] += 1
            entry[2] += frames
            sub = subset_counts.setdefault(r["relpath"].split("/")[0], [0, 0])
            sub[0] += 1
            sub[1] += frames
            clips.append((r["placement_frame_start"], r["placement_frame_stop"],
                          length[r["relpath"]]))
            depth += [f[0][2] for f in r["joints_3d_camera"]]
            root_u += [f[0][0] / r["camera_width"] for f in r["joints_2d"]]
    inputs = {}
    for i in manifest["inputs"]:
        subset = i["relpath"].split("/")[0]
        counted = inputs.setdefault(subset, [0, 0])
        counted[0] += 1
        counted[1] += i["status"] != "ok"
    rig = load_rig("h36m")   # its depth range: the region's grid at pelvis height 0.9 m
    grid = np.array([[x, y, 0.9] for x in np.linspace(*rig.region.x_m, 9)
                     for y in np.linspace(*rig.region.y_m, 9)])
    seen = np.concatenate([c.world_to_camera(grid)[:, 2] for c in rig])
    return {"shards": len(files), "clips": clips, "depth": np.array(depth),
            "rig_depth_m": (float(seen.min()), float(seen.max())),
            "root_u": np.array(root_u),
            "per_split": {k: (len(v[0]), v[1], v[2]) for k, v in split_counts.items()},
            "per_subset": {k: (*inputs[k], *subset_counts.get(k, (0, 0)))
                           for k in inputs},
            "padding": {n: padding_by_loop(clips, n) for n in (81, 351)}}


def percentile_by_hand(values: np.ndarray, p: float) -> float:
    """The p-th percentile, linear between the two nearest ranks of the sorted values."""
    ordered = sorted(values.tolist())
    position = p / 100 * (len(ordered) - 1)
    low = int(math.floor(position))
    high = min(low + 1, len(ordered) - 1)
    return ordered[low] + (position - low) * (ordered[high] - ordered[low])


def test_page_and_inspect_show_the_numbers_of_the_shards(page, parquet_corpus, by_hand,
                                                         capsys):
    folder = parquet_corpus[0]
    assert main(["inspect", str(folder), "--json"]) == 0
    inspected = json.loads(capsys.readouterr().out)
    tables = parse(page).tables
    assert tables["per-split"][0] == ["split", "inputs", "clips", "frames"]
    want_splits = {k: [str(v) for v in counts] for k, counts in by_hand["per_split"].items()}
    assert {r[0]: r[1:] for r in tables["per-split"][1:]} == want_splits
    assert {k: [str(s["inputs"]), str(s["clips"]), str(s["frames"])]
            for k, s in inspected["totals"]["per_split"].items()} == want_splits
    want_subsets = {k: [str(v) for v in counts] for k, counts in by_hand["per_subset"].items()}
    assert tables["per-subset"][0] == ["subset", "inputs", "skipped", "clips", "frames"]
    assert {r[0]: r[1:] for r in tables["per-subset"][1:]} == want_subsets
    assert {k: [str(s[c]) for c in ("inputs", "skipped", "clips", "frames")]
            for k, s in inspected["per_subset"].items()} == want_subsets
    clips = sum(c for _, c, _ in by_hand["per_split"].values())
    frames = sum(f for _, _, f in by_hand["per_split"].values())
    assert f"{by_hand['shards']} shards, {clips} clips, {frames} frames" in page.read_text()
    assert (inspected["shards"], inspected["totals"]["clips"],
            inspected["totals"]["frames"]) == (by_hand["shards"], clips, frames)
    # percentiles of every frame's root depth and root u / width (3 decimals on the page)
    header = tables["percentiles"][0]
    for label, values in (("root depth (m)", by_hand["depth"]),
                          ("root u / width", by_hand["root_u"])):
        row = next(r for r in tables["percentiles"] if r[0] == label)
        for name, cell in zip(header[1:], row[1:], strict=True):
            assert float(cell) == pytest.approx(percentile_by_hand(values, float(name[1:])),
                                                abs=1.5e-3), (label, name)
    assert [header[1], header[-1]] == ["p0", "p100"]
    # window padding by the loop over windows, one window per clip frame
    padding = {r[0]: r[1:] for r in tables["window-padding"][1:]}
    assert padding.keys() == {"81", "351"}
    for n, (ends, cuts, window_frames) in by_hand["padding"].items():
        assert padding[str(n)] == [str(window_frames // n),
                                   f"{100 * cuts / window_frames:.1f} %",
                                   f"{100 * ends / window_frames:.1f} %"]
    # and the share of root depths inside the rig's own range
    lo, hi = by_hand["rig_depth_m"]
    inside = np.mean((by_hand["depth"] >= lo) & (by_hand["depth"] <= hi))
    assert tables["root-depth-ranges"][1][1] == f"{lo:.2f}-{hi:.2f}"
    assert float(tables["root-depth-ranges"][1][3].rstrip(" %")) == pytest.approx(
        100 * inside, abs=0.051)


def test_page_lists_every_skipped_input_with_its_reason_and_count(page, parquet_corpus):
    m = parquet_corpus[1].manifest
    skipped = [i for i in m["inputs"] if i["status"] != "ok"]
    assert len(skipped) == 3 and len({i["reason"] for i in skipped}) == 2   # demo archive
    rows = parse(page).tables["skip-reasons"]
    assert rows[0] == ["inputs", "status", "reason", "files"]
    by_reason = {r[2]: r for r in rows[1:]}
    assert set(by_reason) == {i["reason"] for i in skipped}
    for reason, row in by_reason.items():
        mine = [i["relpath"] for i in skipped if i["reason"] == reason]
        assert row[0] == str(len(mine)) and row[1] == "skipped"
        assert all(relpath in row[3] for relpath in mine)
    assert sum(int(r[0]) for r in rows[1:]) == m["totals"]["inputs_skipped"]


def test_skip_reasons_group_by_reason_most_frequent_first():
    inputs = [{"relpath": f"A/{k}.npz", "status": s, "reason": r}
              for k, (s, r) in enumerate([("ok", None), ("skipped", "b"), ("skipped", "a"),
                                          ("skipped", "b"), ("skipped", None)])]
    got = skip_reasons({"inputs": inputs})
    assert [(g["reason"], g["count"]) for g in got] == [
        ("b", 2), ("(no reason recorded)", 1), ("a", 1)]
    assert got[0]["relpaths"] == ["A/1.npz", "A/3.npz"]


def test_page_renders_in_a_headless_browser(page, tmp_path):
    chromium_or_skip()
    shot = tmp_path / "shot.png"
    done = run_chromium([f"--screenshot={shot}", "--window-size=1200,2000",
                      page.resolve().as_uri()], tmp_path)
    assert shot.is_file(), done.stderr[-2000:]
    image = rgb(shot)
    assert image.shape == (2000, 1200, 3)
    assert image.std() > 30                                      # not blank
    # the figures drew: many saturated (coloured) pixels; text, tables and broken-image
    # icons are grey
    saturation = image.max(-1) - image.min(-1)
    assert (saturation > 80).mean() > 0.03
    dom = run_chromium(["--dump-dom", page.resolve().as_uri()], tmp_path).stdout
    p = PageParser()
    p.feed(dom)
    assert {"figure-image", "figure-yaw_splits", "per-split", "skip-reasons"} <= p.ids
    assert len(p.images) == 6


# ------------------------------------------------------------------------- figures


def test_figures_have_units_counts_colour_bars_and_the_yaw_histogram(viz, parquet_corpus):
    from mocap_pipeline.report.figures import overview_figure, page_figures

    d = collect(parquet_corpus[0])
    stats = corpus_statistics(parquet_corpus[0], d)
    for fig in [overview_figure(d), *page_figures(d).values()]:
        plots = [ax for ax in fig.axes if ax.get_label() != "<colorbar>"]
        for ax in plots:
            assert ax.get_title()
            if ax.name != "polar":
                assert ax.get_xlabel() and ax.get_ylabel(), ax.get_title()
    fig = overview_figure(d)
    bars = [ax for ax in fig.axes if ax.get_label() == "<colorbar>"]
    assert {ax.get_ylabel() for ax in bars} == {"frames per bin",
                                                "joints per bin (log scale)"}
    xlabels = " ".join(ax.get_xlabel() for ax in fig.axes)
    assert "(m)" in xlabels and "image width" in xlabels
    (polar,) = [ax for ax in fig.axes if ax.name == "polar"]
    assert [int(t.get_text()) for t in polar.texts] == stats["yaw_histogram"]
    assert len(polar.patches) == len(stats["yaw_histogram"])
    (cams,) = [ax for ax in fig.axes if ax.get_title().startswith("frames per camera")]
    shown = {t.get_text() for t in cams.texts}
    assert shown == {f"{n:,}" for n in stats["frames_per_camera"].values()}


def test_plot_overview_png(viz, parquet_corpus, tmp_path, capsys):
    out = tmp_path / "overview.png"
    assert main(["report", str(parquet_corpus[0]), "--plot", str(out)]) == 0
    assert json.loads(capsys.readouterr().out.split("\nfigure: ")[0])["clips"] > 0
    image = rgb(out)
    assert image.std() > 30 and len(np.unique(image.reshape(-1, 3), axis=0)) > 200


def test_statistics_are_the_same_from_hdf5(parquet_corpus, hdf5_corpus):
    assert corpus_statistics(hdf5_corpus[0]) == corpus_statistics(parquet_corpus[0])


# ------------------------------------------------------------------------- previews


def test_preview_png_draws_both_sides_in_their_colours(viz, parquet_corpus, some_clip,
                                                       tmp_path, capsys):
    from mocap_pipeline.report.viz import LEFT, MIDDLE, RIGHT

    out = tmp_path / "clip.png"
    assert main(["preview", str(parquet_corpus[0]), "--clip", some_clip, "--out",
                 str(out)]) == 0
    assert str(out) in capsys.readouterr().out
    image = rgb(out)
    assert image.std() > 20                                          # not blank
    assert len(np.unique(image.reshape(-1, 3), axis=0)) > 100        # several colours
    for colour in (LEFT, RIGHT, MIDDLE):
        assert near(image, colour) > 1000, colour   # 4 frames x (2D + 3D) of each side


def test_preview_axes_are_the_image_and_bones_follow_the_joint_names(viz, parquet_corpus,
                                                                     some_clip):
    from matplotlib.patches import Rectangle

    from mocap_pipeline.report.preview import sample_frames, still_figure
    from mocap_pipeline.report.viz import LEFT, MIDDLE, RIGHT

    view = load_clips(parquet_corpus[0], [some_clip])[some_clip]
    assert view.names == parquet_corpus[1].manifest["joint_set"]["names"]
    fig = still_figure(view, frames=3)
    image = [ax for ax in fig.axes if ax.get_title().startswith("2D in the image")]
    zoom = [ax for ax in fig.axes if ax.get_title().startswith("2D zoomed")]
    assert len(image) == len(zoom) == 3 and len(fig.axes) == 9
    for ax in image:
        x0, x1 = ax.get_xlim()
        y0, y1 = ax.get_ylim()
        assert x0 <= 0 < view.width <= x1 and y0 >= view.height > 0 >= y1  # y down
        (border,) = [p for p in ax.patches if isinstance(p, Rectangle)]
        assert (border.get_width(), border.get_height()) == (view.width, view.height)
    for ax, t in zip(zoom, sample_frames(view.num_frames, 3).tolist(), strict=True):
        (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
        uv = view.joints_2d[t]
        assert y0 > y1 and x0 < uv[:, 0].min() and uv[:, 0].max() < x1   # y down, all in
        assert y1 < uv[:, 1].min() and uv[:, 1].max() < y0
    # one line per bone, coloured by the child joint's side, at the frame's 2D joints
    ax, t = image[0], 0
    bones = [(p, j) for j, p in enumerate(view.parents) if p >= 0]
    lines = ax.lines[:len(bones)]
    for line, (p, j) in zip(lines, bones, strict=True):
        name = view.names[j]
        want = LEFT if name.startswith("left_") else RIGHT if name.startswith(
            "right_") else MIDDLE
        assert line.get_color() == want, name
        np.testing.assert_allclose(np.stack(line.get_data(), 1),
                                   view.joints_2d[t][[p, j]])


def test_preview_gif_has_several_frames(viz, parquet_corpus, some_clip, tmp_path):
    from PIL import Image

    out = tmp_path / "clip.gif"
    assert main(["preview", str(parquet_corpus[0]), "--clip", some_clip, "--out", str(out),
                 "--frames", "3"]) == 0
    with Image.open(out) as im:
        assert im.format == "GIF" and im.n_frames == 3
        frames = []
        for k in range(im.n_frames):
            im.seek(k)
            frames.append(np.asarray(im.convert("RGB"), dtype=np.int16))
    assert all(np.abs(frames[k] - frames[k + 1]).sum() > 0 for k in range(2))   # it moves


def test_preview_mp4_needs_ffmpeg(viz, parquet_corpus, some_clip, tmp_path, capsys,
                                  monkeypatch):
    from matplotlib import animation

    out = tmp_path / "clip.mp4"
    args = ["preview", str(parquet_corpus[0]), "--clip", some_clip, "--out", str(out),
            "--frames", "3"]
    if animation.writers.is_available("ffmpeg"):
        assert main(args) == 0 and out.stat().st_size > 0
    monkeypatch.setattr(animation.writers, "is_available", lambda name: False)
    out.unlink(missing_ok=True)
    capsys.readouterr()
    assert main(args) == 2
    assert "MP4 needs ffmpeg" in capsys.readouterr().err and not out.exists()


def test_preview_unknown_clip_exits_2_and_lists_real_ids(parquet_corpus, capsys):
    folder = parquet_corpus[0]
    ids = clip_ids(folder)
    assert main(["preview", str(folder), "--clip", "no/such.npz#0-1.0", "--out",
                 "x.png"]) == 2
    err = capsys.readouterr().err
    assert "'no/such.npz#0-1.0' is not in" in err
    listed = [i for i in ids if repr(i) in err]
    assert len(listed) >= 3
    near_miss = ids[0][:-1] + "9"                 # a view number that does not exist
    assert main(["preview", str(folder), "--clip", near_miss, "--out", "x.png"]) == 2
    assert "close matches" in capsys.readouterr().err


def test_preview_bad_suffix_exits_2(parquet_corpus, some_clip, capsys):
    assert main(["preview", str(parquet_corpus[0]), "--clip", some_clip, "--out",
                 "x.jpg"]) == 2
    assert ".png, .gif, .mp4" in capsys.readouterr().err


def test_load_clips_reads_the_same_clip_from_either_format(parquet_corpus, hdf5_corpus,
                                                           some_clip):
    a = load_clips(parquet_corpus[0], [some_clip])[some_clip]
    b = load_clips(hdf5_corpus[0], [some_clip])[some_clip]
    np.testing.assert_array_equal(a.joints_2d, b.joints_2d)
    np.testing.assert_array_equal(a.joints_3d, b.joints_3d)
    assert (a.width, a.height, a.camera, a.fps) == (b.width, b.height, b.camera, b.fps)


def test_sampled_clips_are_deterministic_and_spread():
    ids = [f"S/{k:03d}.npz#0-10.0" for k in range(100)]
    picked = sample_clip_ids(list(reversed(ids)), 4)
    assert picked == sample_clip_ids(ids, 4) == [ids[12], ids[37], ids[62], ids[87]]
    assert sample_clip_ids(ids[:3], 4) == ids[:3]


# ------------------------------------------------------------------------- robustness


def test_without_matplotlib_the_error_names_the_viz_extra(parquet_corpus, some_clip,
                                                          tmp_path, capsys, monkeypatch):
    for name in [n for n in sys.modules if n.split(".")[0] in ("matplotlib",
                                                               "mpl_toolkits")]:
        monkeypatch.setitem(sys.modules, name, None)
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    folder = str(parquet_corpus[0])
    for args in (["preview", folder, "--clip", some_clip, "--out", str(tmp_path / "a.png")],
                 ["report", folder, "--out", str(tmp_path / "page")],
                 ["report", folder, "--plot", str(tmp_path / "p.png")]):
        assert main(args) == 2, args
        assert "pip install 'mocap-pipeline[viz]'" in capsys.readouterr().err
    assert main(["report", folder]) == 0            # the JSON needs no matplotlib
    assert json.loads(capsys.readouterr().out)["clips"] > 0


@pytest.fixture()
def empty_corpus(parquet_corpus, tmp_path) -> Path:
    """The parquet corpus's manifest with no shards: every input skipped."""
    m = json.loads(json.dumps(parquet_corpus[1].manifest))
    for i in m["inputs"]:
        i.update(status="skipped", clips=0, frames=0, split=None,
                 reason=i["reason"] or "no camera of the rig sees the trajectory")
    m["shards"] = []
    m["totals"].update(clips=0, frames=0, inputs_ok=0, inputs_skipped=len(m["inputs"]),
                       per_split={}, bytes=0)
    (tmp_path / "empty").mkdir()
    (tmp_path / "empty" / "manifest.json").write_text(json.dumps(m))
    return tmp_path / "empty"


def test_empty_corpus_says_so(empty_corpus, tmp_path, capsys):
    plot = tmp_path / "p.png"
    assert main(["report", str(empty_corpus), "--plot", str(plot), "--out",
                 str(tmp_path / "page")]) == 0
    out, err = capsys.readouterr()
    assert json.loads(out.split("\nreport: ")[0]) == {"clips": 0}
    assert "empty corpus" in err and not plot.exists()
    p = parse(tmp_path / "page" / "index.html")
    assert "empty" in p.ids and p.images == []
    rows = p.tables["skip-reasons"][1:]
    assert sum(int(r[0]) for r in rows) == len(json.loads(
        (empty_corpus / "manifest.json").read_text())["inputs"])
    assert main(["preview", str(empty_corpus), "--clip", "x", "--out",
                 str(tmp_path / "x.png")]) == 2
    assert "empty corpus" in capsys.readouterr().err


def test_report_imports_without_matplotlib(tmp_path):
    code = ("import sys; sys.modules['matplotlib'] = None; "
            "import mocap_pipeline.report, mocap_pipeline.cli; print('ok')")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120, cwd=tmp_path,
                          env={**os.environ, "PYTHONPATH": str(Path(__file__).parents[1])})
    assert done.stdout.strip() == "ok", done.stderr[-2000:]


# ------------------------------------------------------------- window padding and depth


def padding_by_loop(clips, window):
    """(padded beyond sequence ends, padded beyond clip cuts, window frames): one window
    of `window` frames centred on every frame of every clip, every frame looked at."""
    half = window // 2
    ends = cuts = frames = 0
    for start, stop, total in clips:
        for centre in range(start, stop):
            for index in range(centre - half, centre + half + 1):
                frames += 1
                if index < 0 or index >= total:
                    ends += 1
                elif index < start or index >= stop:
                    cuts += 1
    return ends, cuts, frames


@pytest.mark.parametrize("window", [1, 7, 81])
def test_window_padding_matches_a_loop_over_windows(window):
    from mocap_pipeline.report.padding import window_padding

    rng = np.random.default_rng(window)
    clips = [(0, 5, 5), (0, 300, 300), (10, 60, 200), (150, 200, 200), (3, 4, 9)]
    for _ in range(12):
        total = int(rng.integers(1, 400))
        start = int(rng.integers(0, total))
        clips.append((start, int(rng.integers(start + 1, total + 1)), total))
    got = window_padding(*np.array(clips).T, window)
    ends, cuts, frames = padding_by_loop(clips, window)
    assert got["window_frames"] == frames
    assert got["sequence_ends"] == pytest.approx(ends / frames, abs=1e-6)
    assert got["clip_cuts"] == pytest.approx(cuts / frames, abs=1e-6)
    assert window == 1 or got["clip_cuts"] > 0


def test_report_prints_window_padding_and_depth_against_the_rig(parquet_corpus, by_hand,
                                                                capsys):
    folder = parquet_corpus[0]
    assert main(["report", str(folder)]) == 0
    stats = json.loads(capsys.readouterr().out)
    for n, (ends, cuts, frames) in by_hand["padding"].items():
        got = stats["window_padding"][str(n)]
        assert got["window_frames"] == frames
        assert got["sequence_ends"] == pytest.approx(ends / frames, abs=1e-6)
        assert got["clip_cuts"] == pytest.approx(cuts / frames, abs=1e-6)
    lo, hi = by_hand["rig_depth_m"]
    got = stats["root_depth_vs_rig"]["rig"]
    assert got["range_m"] == pytest.approx([lo, hi], abs=1e-4)
    depth = by_hand["depth"]
    below = np.mean(depth < lo)
    above = np.mean(depth > hi)
    assert got["below"] == pytest.approx(below, abs=1e-5)
    assert got["above"] == pytest.approx(above, abs=1e-5)
    assert got["inside"] == pytest.approx(1 - below - above, abs=1e-5)
    assert "configured" not in stats["root_depth_vs_rig"]  # the region rule: no range


def test_hours_count_each_input_at_its_own_rate():
    from mocap_pipeline.report.tables import corpus_hours

    manifest = {"config": {"fps": 25.0, "fps_by_relpath": {"TS5/annot_data.mat": 50.0}},
                "inputs": [{"relpath": "TS1/annot_data.mat", "frames": 9000},
                           {"relpath": "TS5/annot_data.mat", "frames": 18000}]}
    assert corpus_hours(manifest) == pytest.approx((9000 / 25 + 18000 / 50) / 3600)
    manifest["config"].pop("fps_by_relpath")  # AMASS corpora: one rate
    assert corpus_hours(manifest) == pytest.approx(27000 / 25 / 3600)
