"""Content that is consistent but impossible (issue 20, surfaces 8 and 9).

A corpus edited and then re-hashed (each edited shard rewritten with its own content
checksum, the manifest's and the part-manifest's size and sha256 updated, the 2D projected
again through the stored camera) passes every check but the physical plausibility ones:
``validate`` must say which clip breaks which bound, one line each, exit 1. The bounds
come from a YAML file checked key by key (one line, exit 2). The report flags implausible
statistics, and its memory does not grow with the corpus's frames.
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
import shutil
import tracemalloc
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import yaml

from mocap_pipeline.cameras import Camera
from mocap_pipeline.cli import main
from mocap_pipeline.config import load_config
from mocap_pipeline.files import sha256_file
from mocap_pipeline.regressors import load_joint_set
from mocap_pipeline.report import collect, corpus_statistics
from mocap_pipeline.report.sampling import FrameSample, ItemSample
from mocap_pipeline.runner import run
from mocap_pipeline.shards import read_shard, write_shard
from tests.conftest import CORPUS_CONFIG

H36M17 = load_joint_set("h36m17")
J = {name: H36M17.index(name) for name in H36M17.names}
#: the demo corpora's frame rate (CORPUS_CONFIG)
FPS = 50.0


# ------------------------------------------------------------------ corrupt, then re-hash


def rehash(folder: Path, edit: Callable, shard: int = 0, clips: slice = slice(0, 1)) -> str:
    """Apply `edit` (Clip or WorldClip -> the same, edited) to the `clips` of the
    `shard`-th shard, rewrite it (its content checksum recomputed), project a view clip's
    2D again through its stored camera, and update the manifest's and the part-manifest's
    bytes and sha256: only a check of what the content means can tell. Returns the first
    edited clip's id."""
    manifest = json.loads((folder / "manifest.json").read_text())
    entry = manifest["shards"][shard]
    path = folder / entry["path"]
    old = dict(entry)
    stored, meta = read_shard(path)
    for i in range(len(stored))[clips]:
        clip = edit(stored[i])
        if hasattr(clip, "joints_2d"):
            camera = Camera.from_dict(clip.camera)
            pixels = camera.project(clip.joints_3d_camera.astype(np.float64))
            clip = dataclasses.replace(clip, joints_2d=pixels.astype(np.float32))
        stored[i] = clip
    write_shard(path, stored, joint_set=meta["joint_set"], joint_names=meta["joint_names"],
                extra=meta["extra"])
    entry.update(bytes=path.stat().st_size, sha256=sha256_file(path))
    manifest["totals"]["bytes"] += entry["bytes"] - old["bytes"]
    (folder / "manifest.json").write_text(json.dumps(manifest, indent=1))
    for part_path in (folder / "parts").glob("*.json"):
        part = json.loads(part_path.read_text())
        if part.get("shard") == old:
            part["shard"] = dict(entry)
            part_path.write_text(json.dumps(part, indent=1))
    return stored[clips.start].clip_id


def joints_of(clip) -> np.ndarray:
    """A copy of the clip's 3D joints (T, J, 3) float32: camera frame, or world (z up)."""
    world = not hasattr(clip, "joints_3d_camera")
    return (clip.joints_3d_world if world else clip.joints_3d_camera).copy()


def with_joints(clip, joints: np.ndarray):
    name = "joints_3d_camera" if hasattr(clip, "joints_3d_camera") else "joints_3d_world"
    return dataclasses.replace(clip, **{name: joints.astype(np.float32)})


def shift(offset_m) -> Callable:
    """Every joint of every frame moved by `offset_m` (3,) metres."""
    return lambda clip: with_joints(clip, joints_of(clip) + np.float32(offset_m))


def shrink(factor: float) -> Callable:
    """The body scaled about its root in every frame (the root's path unchanged)."""
    def edit(clip):
        x = joints_of(clip)
        root = x[:, :1]
        return with_joints(clip, root + factor * (x - root))
    return edit


def grow(last: float) -> Callable:
    """The body scaled about its root by 1 at the first frame rising to `last` at the end."""
    def edit(clip):
        x = joints_of(clip)
        root = x[:, :1]
        scale = np.linspace(1.0, last, len(x), dtype=np.float32)[:, None, None]
        return with_joints(clip, root + scale * (x - root))
    return edit


def jump(frame: int, metres: float) -> Callable:
    """The body teleported `metres` between frames `frame` - 1 and `frame`: from `frame`
    on, away from the camera along the ray to the root (a view clip; the 2D stays in the
    image), or along world x (a world clip)."""
    def edit(clip):
        x = joints_of(clip)
        if hasattr(clip, "joints_3d_camera"):
            ray = x[frame, J["pelvis"]] / np.linalg.norm(x[frame, J["pelvis"]])
        else:
            ray = np.array([1.0, 0.0, 0.0], dtype=np.float32)
        x[frame:] += np.float32(metres) * ray
        return with_joints(clip, x)
    return edit


def swap(left: list[str], right: list[str]) -> Callable:
    """The joints named in `left` and `right` trade places (their names are shuffled)."""
    a, b = [J[n] for n in left], [J[n] for n in right]

    def edit(clip):
        x = joints_of(clip)
        x[:, a + b] = x[:, b + a]
        return with_joints(clip, x)
    return edit


def nod(amplitude: float) -> Callable:
    """The head (neck_nose and head) moved along the thorax-to-nose line back and forth,
    that bone's length times 1 -/+ `amplitude` (a head nodding: not a rigid segment)."""
    def edit(clip):
        x = joints_of(clip)
        bone = x[:, J["neck_nose"]] - x[:, J["thorax"]]
        wave = np.sin(np.linspace(0, 4 * np.pi, len(x), dtype=np.float32))[:, None]
        x[:, [J["neck_nose"], J["head"]]] += (amplitude * wave * bone)[:, None]
        return with_joints(clip, x)
    return edit


LEFT_ARM = ["left_shoulder", "left_elbow", "left_wrist"]
RIGHT_LEG = ["right_hip", "right_knee", "right_ankle"]
MIRROR = ([H36M17.names[j] for j in H36M17.flip_left],
          [H36M17.names[j] for j in H36M17.flip_right])

#: a number as the lines print it
NUM = r"-?[\d.]+"

# (id, corpus, edit, expected line after ``<shard>: plausible: <clip label>: ``, exit code)
# The edit is the only change; None: no line (the edit cannot be seen, or is not one).
CASES = [
    ("subject 1 km from the camera", "views", shift([0.0, 0.0, 1000.0]),
     r"root depth 100\d\.?\d* m at frame \d+, outside 1.06-9.33 m \(the rig h36m's own "
     r"3.06-7.33 m, widened by depth_slack_m 2 m\)", 1),
    ("1 cm tall person", "views", shrink(0.006),
     rf"bone \S+ {NUM} m long on average, outside the (thigh|shank|upper arm|forearm|bone) "
     rf"range {NUM}-{NUM} m \(and \d+ more of 16 bones\) \((stature_m, limb_slack|bone_m)\)",
     1),
    ("a 3 m jump between two frames", "views", jump(12, 3.0),
     r"root speed (?P<speed>[\d.]+) m/s at frame 12 > 15 m/s \(root_speed_m_s\)", 1),
    ("head and ankle swapped", "views", swap(["head"], ["right_ankle"]),
     rf"bone (neck_nose->head|right_knee->right_ankle) {NUM} m long on average, outside "
     rf"the (bone|shank) range {NUM}-{NUM} m \(and 1 more of 16 bones\) "
     r"\((bone_m|stature_m, limb_slack)\)", 1),
    ("left arm and right leg swapped", "views", swap(LEFT_ARM, RIGHT_LEG),
     rf"bones pelvis->left_hip {NUM} m and pelvis->right_hip {NUM} m differ by {NUM} m > "
     r"0.08 m \(bone_asymmetry_m\)", 1),
    ("a body growing by 80 % within a clip", "views", grow(1.8),
     rf"bone \S+ changes length by \d+% within the clip \({NUM} to {NUM} m\) > 25% "
     r"\(bone_spread\)", 1),
    # thorax to nose is not a rigid segment: its length may change (its range still holds)
    ("a head nodding: thorax to nose 0.7-1.3 times its length", "views", nod(0.3), None, 0),
    # a whole left-right mirror of the names keeps every length and its mirror's: only
    # the body's handedness changes, which no length, speed or depth shows
    ("every left joint named right and back", "views", swap(*MIRROR), None, 0),
    ("root 1.5 km from the world origin", "world", shift([1500.0, 0.0, 0.0]),
     r"root 1[45]\d\d\.?\d* m from the world origin on the floor at frame \d+ > 100 m "
     r"\(world_radius_m\)", 1),
    ("subject 50 m above the floor", "world", shift([0.0, 0.0, 50.0]),
     r"root height 5\d\.?\d* m at frame \d+, outside -1-4 m \(world_root_height_m\)", 1),
    ("world: a 4 m jump between two frames", "world", jump(5, 4.0),
     r"root speed (?P<speed>[\d.]+) m/s at frame 5 > 15 m/s \(root_speed_m_s\)", 1),
]


@pytest.fixture(scope="module")
def world_corpus(workspace, demo_archive, tmp_path_factory) -> Path:
    """A small world corpus: one sequence of the demo archive (CORPUS_CONFIG, store:
    world)."""
    root = tmp_path_factory.mktemp("world")
    source = "CMU/02/02_01_poses.npz"
    (root / "amass" / source).parent.mkdir(parents=True)
    shutil.copy(demo_archive / source, root / "amass" / source)
    (root / "models").symlink_to(workspace / "models", target_is_directory=True)
    settings = yaml.safe_load(CORPUS_CONFIG.format(fmt="parquet")) | {"store": "world"}
    (root / "world.yaml").write_text(yaml.safe_dump(settings))
    cfg = load_config(root / "world.yaml", output=str(root / "corpus"))
    run(cfg, workers=1, progress=False)
    return Path(cfg.output)


def corpus_of(kind: str, request) -> Path:
    """The session's view corpus (``views``) or this module's world corpus (``world``),
    made only when a case needs it."""
    if kind == "views":
        return request.getfixturevalue("parquet_corpus")[0]
    return request.getfixturevalue("world_corpus")


def validate(folder: Path, capsys, *extra: str) -> tuple[int, list[str]]:
    """validate's exit code and its problem lines (after the summary line)."""
    code = main(["validate", str(folder), "--max-problems", "0", *extra])
    out = capsys.readouterr().out.splitlines()
    assert out and out[0].startswith(f"{folder}: "), out
    return code, out[1:]


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_consistent_but_impossible_content(case, request, tmp_path, capsys):
    _, kind, edit, expected, code = case
    folder = shutil.copytree(corpus_of(kind, request), tmp_path / "corpus")
    clip_id = rehash(folder, edit)
    got_code, lines = validate(folder, capsys)
    assert "Traceback" not in "\n".join(lines)
    assert got_code == code, lines
    if expected is None:
        assert lines == []
        return
    # only the plausibility checks see it: every other check holds on the re-hashed corpus
    assert lines and all(": plausible: clip " in line for line in lines), lines
    label = re.escape(f"clip {clip_id!r}") + (" view '[^']+'" if kind == "views" else "")
    prefix = re.escape(f"{folder / 'shard-00000.parquet'}: plausible: ") + label + ": "
    found = [m for line in lines if (m := re.fullmatch(prefix + expected, line))]
    assert len(found) == 1, lines   # one line for the clip and the bound
    if "speed" in found[0].groupdict():  # the jump's own speed: metres / (1 / fps)
        metres = 3.0 if kind == "views" else 4.0
        # the body's own motion within the frame adds or takes a few m/s at most
        assert float(found[0]["speed"]) == pytest.approx(metres * FPS, abs=8.0)


def test_bounds_file_loosens_a_bound_and_schema_only_skips_them(parquet_corpus, tmp_path,
                                                               capsys):
    folder = shutil.copytree(parquet_corpus[0], tmp_path / "corpus")
    rehash(folder, jump(12, 3.0))
    assert validate(folder, capsys)[0] == 1
    loose = tmp_path / "bounds.yaml"
    loose.write_text("# a vehicle, not a runner\nroot_speed_m_s: 500\ndepth_slack_m: 5\n")
    assert validate(folder, capsys, "--bounds", str(loose)) == (0, [])
    strict = tmp_path / "strict.yaml"
    strict.write_text("stature_m: [1.95, 2.3]\n")   # every demo body is shorter
    code, lines = validate(folder, capsys, "--bounds", str(strict))
    assert code == 1 and any("range" in line and "(stature_m, limb_slack)" in line
                             for line in lines)
    assert validate(folder, capsys, "--schema-only") == (0, [])


def test_world_radius_is_the_floor_distance_of_the_root(world_corpus, tmp_path, capsys):
    """world_radius_m bounds the root's distance from the origin on the floor (x, y), not
    in space: a bound between the farthest floor distance and the farthest 3D distance
    (the root stands ~1 m high) passes, one just under the floor distance does not."""
    folder = shutil.copytree(world_corpus, tmp_path / "corpus")
    stored, meta = read_shard(folder / "shard-00000.parquet")
    root = meta["joint_names"].index("pelvis")
    floor = max(math.hypot(float(x), float(y)) for c in stored
                for x, y, _ in c.joints_3d_world[:, root])
    space = max(math.dist((0, 0, 0), p) for c in stored for p in c.joints_3d_world[:, root])
    assert space > floor + 0.05                # room for a bound between the two
    between = tmp_path / "between.yaml"
    between.write_text(f"world_radius_m: {(floor + space) / 2}\n")
    assert validate(folder, capsys, "--bounds", str(between)) == (0, [])
    under = tmp_path / "under.yaml"
    under.write_text(f"world_radius_m: {floor - 0.01}\n")
    code, lines = validate(folder, capsys, "--bounds", str(under))
    found = [re.search(r"root ([\d.]+) m from the world origin on the floor", line)
             for line in lines]
    assert code == 1 and any(found), lines
    assert max(float(m[1]) for m in found if m) == pytest.approx(floor, rel=1e-3)


# key: value in the bounds file -> the one line's tail after "<file>: "
BAD_BOUNDS = [
    ("root_speed_m_s: -3", r"key 'root_speed_m_s' = -3 must be a finite number above 0 "
     r"\(default 15.0\)"),
    ("root_speed_m_s: .nan", r"key 'root_speed_m_s' = nan must be a finite number above 0"),
    ("root_speed_m_s: true", r"key 'root_speed_m_s' = True must be a finite number"),
    ("root_speed_m_s: '12'", r"key 'root_speed_m_s' = '12' must be a finite number"),
    ("limb_slack: 1.5", r"key 'limb_slack' = 1.5 must be a finite number at least 0 and "
     r"below 1 \(default 0.3\)"),
    ("stature_m: [2.1, 1.4]", r"key 'stature_m' = \[2.1, 1.4\] must be \[lo, hi\], two "
     r"finite numbers with lo < hi, both above 0 \(default \[1.4, 2.1\]\)"),
    ("stature_m: 1.7", r"key 'stature_m' = 1.7 must be \[lo, hi\]"),
    ("bone_m: [0.01, .inf]", r"key 'bone_m' = \[0.01, inf\] must be \[lo, hi\]"),
    ("world_root_height_m: [0, 1, 2]", r"key 'world_root_height_m' = \[0, 1, 2\] must be "
     r"\[lo, hi\], two finite numbers with lo < hi \(default"),
    ("speed_limit: 3", r"unknown key\(s\) speed_limit; allowed: stature_m, limb_slack, "),
    ("[1, 2]", r"expected a mapping of keys at the top level"),
]


@pytest.mark.parametrize("text, tail", BAD_BOUNDS, ids=[b[0] for b in BAD_BOUNDS])
def test_bad_bounds_are_one_line_exit_2(text, tail, parquet_corpus, tmp_path, capsys):
    path = tmp_path / "bounds.yaml"
    path.write_text(text + "\n")
    assert main(["validate", str(parquet_corpus[0]), "--bounds", str(path)]) == 2
    out, err = capsys.readouterr()
    assert out == "" and len(err.strip().splitlines()) == 1, err
    assert re.fullmatch(rf"error: {re.escape(str(path))}: {tail}.*", err.strip()), err


# ----------------------------------------------------------------------------- the report


def test_report_warns_of_an_implausible_median_depth(parquet_corpus, tmp_path, capsys):
    folder = shutil.copytree(parquet_corpus[0], tmp_path / "corpus")
    manifest = json.loads((folder / "manifest.json").read_text())
    for k in range(len(manifest["shards"])):   # every subject 1 km away
        rehash(folder, shift([0.0, 0.0, 1000.0]), shard=k, clips=slice(0, None))
    assert main(["report", str(folder)]) == 0
    out, err = capsys.readouterr()
    stats = json.loads(out)
    median = stats["root_depth_m"]["p50"]
    assert 1000 < median < 1010
    line = (f"median root depth {median:,.1f} m is outside the rig's own depth range "
            "3.06-7.33 m: run `mocap-pipeline validate` on the corpus")
    assert stats["warnings"] == [line]
    assert f"warning: {folder}: {line}" in err.splitlines()
    assert corpus_statistics(parquet_corpus[0])["warnings"] == []


def test_report_warns_of_a_world_root_high_above_the_floor(world_corpus, tmp_path, capsys):
    folder = shutil.copytree(world_corpus, tmp_path / "corpus")
    rehash(folder, shift([0.0, 0.0, 50.0]), clips=slice(0, None))
    assert main(["report", str(folder), "--fresh-windows", "0"]) == 0
    out, err = capsys.readouterr()
    (line,) = json.loads(out)["warnings"]
    assert re.fullmatch(r"median root height 5\d\.\d m is outside -1-4 m \(the floor is "
                        r"near z = 0\): run `mocap-pipeline validate` on the corpus", line)
    assert f"warning: {folder}: {line}" in err.splitlines()


def tiled(folder: Path, copies: int, out: Path) -> Path:
    """A corpus folder listing every shard of `folder` `copies` times (links, new names):
    as many more frames, the same values."""
    out.mkdir()
    manifest = json.loads((folder / "manifest.json").read_text())
    shards = []
    for _ in range(copies):
        for shard in manifest["shards"]:
            name = f"shard-{len(shards):05d}{Path(shard['path']).suffix}"
            (out / name).symlink_to((folder / shard["path"]).resolve())
            shards.append({**shard, "path": name})
    (out / "manifest.json").write_text(json.dumps({**manifest, "shards": shards}))
    return out


def traced_peak(fn: Callable) -> tuple[int, object]:
    """(peak bytes Python and NumPy allocated while fn ran, its result)."""
    tracemalloc.start()
    try:
        result = fn()
        return tracemalloc.get_traced_memory()[1], result
    finally:
        tracemalloc.stop()


def test_report_memory_does_not_grow_with_the_frames(parquet_corpus, world_corpus, tmp_path):
    one = parquet_corpus[0]
    four = tiled(one, 4, tmp_path / "four")
    exact = collect(one)                       # all frames kept; warms imports and caches
    frames = exact.num_frames
    assert len(exact.frame_values) == frames   # a corpus this small is kept whole ...
    assert corpus_statistics(one, collect(one, sample_frames=frames)) == \
        corpus_statistics(one, exact)          # ... to the last frame
    peak_one, _ = traced_peak(lambda: collect(one, sample_frames=500))
    peak_four, sample = traced_peak(lambda: collect(four, sample_frames=500))
    assert sample.num_frames == 4 * frames and len(sample.frame_values) == 500
    # what grows is per clip (ids, cameras, frame ranges: ~5 bytes a frame here); keeping
    # any per-frame float64 value would add 8 bytes a frame and more
    assert (peak_four - peak_one) / (3 * frames) < 8
    # the sample is uniform: its percentiles sit near the exact ones (each frame is there
    # 4 times), p0 / p100 are exact
    stats, whole = corpus_statistics(four, sample), corpus_statistics(one, exact)
    depth = np.sort(exact.depth_m)
    for p, value in stats["root_depth_m"].items():
        rank = np.searchsorted(depth, value) / len(depth)
        # 500 draws: a quantile's rank has a standard deviation of at most 0.5 / sqrt(500)
        # = 0.022; 0.1 is 4.5 of them
        assert rank == pytest.approx(int(p[1:]) / 100, abs=0.1), p
    for p in ("p0", "p100"):
        assert stats["root_depth_m"][p] == whole["root_depth_m"][p]
    assert stats["root_depth_vs_rig"] == whole["root_depth_vs_rig"]   # counts: exact
    world = collect(world_corpus, sample_frames=50)
    heights = collect(world_corpus).root_height_m
    assert len(world.root_height_m) == 50 < len(heights)
    assert world.root_height_extremes_m == (heights.min(), heights.max())


@pytest.mark.parametrize("size, batches", [(5, [3, 0, 7, 1, 20]), (1000, [300] * 10),
                                           (50, [2000, 1, 1, 500]), (7, [7])])
def test_frame_sample_is_the_smallest_keys_of_a_full_sort(size, batches):
    """The buffered sample against the slow obvious one: draw the same keys (one
    ``random`` call per batch of the seeded generator), sort all of them, keep the rows
    of the `size` smallest in their order; extremes over every row."""
    sample, rng = FrameSample(2, size, seed=3), np.random.default_rng(3)
    rows, keys = [], []
    for m in batches:
        start = sum(len(r) for r in rows)
        batch = np.column_stack([np.arange(start, start + m), -np.arange(start, start + m)])
        sample.add(batch)
        rows.append(batch.astype(np.float64))
        keys.append(rng.random(m) if m else np.zeros(0))
    every, drawn = np.concatenate(rows), np.concatenate(keys)
    expected = every[np.sort(np.argsort(drawn, kind="stable")[:size])]
    assert np.array_equal(sample.values, expected)
    assert sample.count == len(every)
    assert np.array_equal(sample.lo, every.min(0)) and np.array_equal(sample.hi, every.max(0))
    items = ItemSample(size, seed=3)
    for i in range(len(every)):
        items.add(i)
    assert len(items.items) == min(size, len(every)) and items.items == sorted(items.items)
