"""World corpora (``store: world``): every resampled sequence once and whole, in the world
frame, no views. They round-trip through run, validate, schema, inspect, report, preview,
export and the loader in both formats; their joints are the view corpus's before placement
and smplx's full forward pass with the regressor; their bytes do not depend on workers or
resumes; readers of stored views refuse them in one line; their training windows pad only
at the sequences' own ends."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import h5py
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import torch
import yaml

from mocap_pipeline.body import find_dmpl_file, find_model_file, load_body_model
from mocap_pipeline.cameras import load_rig
from mocap_pipeline.cameras.depth import rig_depth_range
from mocap_pipeline.cli import main
from mocap_pipeline.config import load_config
from mocap_pipeline.errors import ConfigError
from mocap_pipeline.loader import Corpus, PoseWindows, WindowSpec, make_loader, window_indices
from mocap_pipeline.loader.view_sample import sample_fresh_views
from mocap_pipeline.placement import Placement, yaw_matrix
from mocap_pipeline.projection import project_view
from mocap_pipeline.regressors import load_joint_set, load_regressor
from mocap_pipeline.resample import resample
from mocap_pipeline.runner import run
from mocap_pipeline.shards import read_shard, schema_errors, validate_corpus
from mocap_pipeline.sources.amass import read_motion
from mocap_pipeline.sources.h36m import read_npz_object
from tests.conftest import CORPUS_CONFIG
from tests.helpers import reference_joints
from uplift.fresh_validation import FreshValidationSet
from uplift.model import ModelConfig, UpliftUpsample
from uplift.recipe import TrainConfig
from uplift.train import train

pytestmark = [
    # two threads on a shared 2-core machine are several times slower than one
    pytest.mark.usefixtures("one_torch_thread"),
    pytest.mark.filterwarnings("ignore::UserWarning"),  # the synthetic-corpus notice
]

SPEC = WindowSpec(81, 2, (4, 10, 20))
#: float32 storage of world joints within ~10 m of the origin: spacing 1e-6 m; a placement
#: and its inverse in float64 add nothing measurable, so 2e-5 m leaves room for rounding only
PLACEMENT_TOL_M = 2e-5
#: the fast float32 joints against smplx's float64 forward pass (as tests/test_joints.py)
SMPLX_TOL_M = 1e-4


def run_cli(*args) -> int:
    return main([*map(str, args)])


def world_config(workspace: Path, fmt: str, name: str, **extra: object) -> Path:
    """A config beside the session's workspace: CORPUS_CONFIG as a world corpus (or with
    the given keys instead)."""
    settings = yaml.safe_load(CORPUS_CONFIG.format(fmt=fmt)) | {"store": "world"} | extra
    path = workspace / f"{name}.yaml"
    path.write_text(yaml.safe_dump(settings))
    return path


def make(workspace: Path, fmt: str, name: str, workers: int = 1, **extra) -> Path:
    cfg = load_config(world_config(workspace, fmt, name, **extra),
                      output=str(workspace / name))
    run(cfg, workers=workers, progress=False)
    return Path(cfg.output)


@pytest.fixture(scope="module")
def world_corpora(workspace) -> dict[str, Path]:
    """The demo archive as a world corpus, in each format."""
    return {fmt: make(workspace, fmt, f"world-{fmt}") for fmt in ("parquet", "hdf5")}


@pytest.fixture(scope="module")
def placed_corpus(workspace) -> Path:
    """The demo archive as a view corpus cut into clips of 60 frames that keeps its placed
    world joints (one view per clip)."""
    return make(workspace, "parquet", "placed", store="views", keep_world=True,
                views_per_sequence=1, placement={"clip_frames": 60, "min_clip_frames": 30})


def manifest_of(folder: Path) -> dict:
    return json.loads((folder / "manifest.json").read_text())


def world_clips(folder: Path) -> dict[str, np.ndarray]:
    """relpath -> (T, J, 3) world joints of every clip, read by mocap_pipeline."""
    out = {}
    for shard in manifest_of(folder)["shards"]:
        for clip in read_shard(folder / shard["path"])[0]:
            assert clip.relpath not in out  # one clip per sequence
            out[clip.relpath] = clip.joints_3d_world
    return out


def raw_world_clips(folder: Path) -> dict[str, np.ndarray]:
    """relpath -> (T, J, 3) world joints, read with pyarrow or h5py alone."""
    out = {}
    for shard in manifest_of(folder)["shards"]:
        path = folder / shard["path"]
        if path.suffix == ".parquet":
            for row in pq.read_table(path).to_pylist():
                out[row["relpath"]] = np.array(row["joints_3d_world"], np.float32)
        else:
            with h5py.File(path) as f:
                off = f["clips/offsets"][()]
                for i, rel in enumerate(f["clips/relpath"].asstr()[()]):
                    out[rel] = f["frames/joints_3d_world"][off[i]:off[i + 1]]
    return out


# ----------------------------------------------------------------------- what is stored


@pytest.mark.parametrize("fmt", ["parquet", "hdf5"])
def test_each_sequence_is_stored_once_whole_in_the_world_frame(world_corpora, parquet_corpus,
                                                               fmt):
    folder = world_corpora[fmt]
    assert validate_corpus(folder) == []
    assert validate_corpus(folder, schema_only=True) == []
    m = manifest_of(folder)
    assert m["schema_version"] == "1.1" and m["config"]["store"] == "world"
    assert m["world"]["rig"] == {"spec": "h36m", "name": "h36m", "cameras": 28}
    assert "z up" in m["world"]["frame"]
    ok = [i for i in m["inputs"] if i["status"] == "ok"]
    assert len(ok) == 13 and all(i["clips"] == 1 for i in ok)
    # each input's length: where the view corpus's clips of it end (same config, 2 views)
    views_folder = parquet_corpus[0]
    stops: dict[str, int] = {}
    for shard in manifest_of(views_folder)["shards"]:
        for clip in read_shard(views_folder / shard["path"])[0]:
            stops[clip.relpath] = max(stops.get(clip.relpath, 0),
                                      clip.placement["frame_stop"])
    clips = world_clips(folder)
    assert {rel: len(j) for rel, j in clips.items()} == stops
    assert m["totals"]["frames"] == sum(stops.values())
    # tasks are planned by the frames stored once: shards of about shard_frames (1500; the
    # header estimate may miss each input's length by a frame)
    sizes = [s["frames"] for s in m["shards"]]
    assert all(n >= 1500 - len(m["inputs"]) for n in sizes[:-1]) and len(sizes) == 2
    # the view corpus (no cuts here) stores every frame once per view, the world corpus once
    views = manifest_of(views_folder)
    assert views["totals"]["frames"] == views["config"]["views_per_sequence"] * \
        m["totals"]["frames"]
    for shard in m["shards"]:
        path = folder / shard["path"]
        clips_in, meta = read_shard(path)
        assert meta["schema_version"] == "1.1" and meta["corpus_kind"] == "world"
        assert all(c.clip_id == f"{c.relpath}#0-{c.num_frames}" for c in clips_in)
        if fmt == "parquet":
            names = pq.read_schema(path).names
        else:
            with h5py.File(path) as f:
                names = list(f["clips"]) + list(f["frames"])
        assert "joints_3d_world" in names
        assert not any(n.startswith(("camera", "placement", "joints_2d", "joints_3d_c"))
                       for n in names)


def test_parquet_and_hdf5_hold_the_same_joints(world_corpora):
    a, b = (raw_world_clips(world_corpora[f]) for f in ("parquet", "hdf5"))
    assert sorted(a) == sorted(b)
    for rel in a:
        assert np.array_equal(a[rel], b[rel])
    ours = world_clips(world_corpora["parquet"])
    assert all(np.array_equal(ours[rel], a[rel]) for rel in a)


def test_world_joints_are_the_view_corpus_joints_before_placement(world_corpora,
                                                                  placed_corpus):
    """Undo each view's placement (X = Rz(-yaw) (X' - offset)) on the view corpus's kept
    world joints: the world corpus's joints of those frames come back."""
    world = world_clips(world_corpora["parquet"])
    checked = 0
    for shard in manifest_of(placed_corpus)["shards"]:
        for clip in read_shard(placed_corpus / shard["path"])[0]:
            p = clip.placement
            back = (clip.joints_3d_world.astype(np.float64) - np.asarray(p["offset_m"])) \
                @ yaw_matrix(-p["yaw_rad"]).T
            mine = world[clip.relpath][p["frame_start"]:p["frame_stop"]]
            assert np.abs(back - mine).max() <= PLACEMENT_TOL_M
            checked += 1
    assert checked >= 13


@pytest.mark.parametrize("relpath", ["CMU/01/01_01_poses.npz",
                                     "BMLrub/rub001/0007_normal_walk1_stageii.npz"])
def test_world_joints_equal_smplx_forward_and_the_regressor(world_corpora, workspace,
                                                            relpath):
    """The slow obvious path: the resampled motion through smplx's full mesh, times the
    regressor's vertex weights (SMPL-H with DMPLs, SMPL-X with its template)."""
    root = workspace / "amass"
    motion = read_motion(root / relpath, root=root)
    motion = resample(motion, 50.0)
    models = workspace / "models"
    dmpl = find_dmpl_file(models, motion.gender) if motion.model_type != "smplx" else None
    model = load_body_model(find_model_file(models, motion.model_type, motion.gender),
                            model_type=motion.model_type, gender=motion.gender,
                            dmpl_path=dmpl)
    reg = load_regressor("h36m17", model, load_joint_set("h36m17"))
    want = reference_joints(model, reg, motion.poses, motion.betas, motion.trans,
                            motion.dmpls if dmpl else None, v_template=motion.v_template,
                            expression=motion.expression if model.exprdirs is not None
                            else None)
    got = world_clips(world_corpora["parquet"])[relpath]
    assert got.shape == want.shape
    assert np.abs(got - want).max() <= SMPLX_TOL_M


@pytest.mark.slow
def test_same_bytes_with_two_workers_and_after_a_resume(world_corpora, workspace):
    one = world_corpora["parquet"]
    two = make(workspace, "parquet", "world-two", workers=2)
    listed = [s["path"] for s in manifest_of(one)["shards"]]
    assert len(listed) >= 2
    for name in listed + ["manifest.json"]:
        if name == "manifest.json":  # the paths of input and output differ, nothing else
            a, b = manifest_of(one), manifest_of(two)
            for m in (a, b):
                for key in ("input", "output", "body_models"):
                    m["config"].pop(key)
            assert a == b
        else:
            assert (one / name).read_bytes() == (two / name).read_bytes()
    # a lost shard and part: redone to the same bytes; the others resumed
    (two / listed[0]).unlink()
    (two / "parts" / Path(listed[0]).with_suffix(".json").name).unlink()
    cfg = load_config(workspace / "world-two.yaml", output=str(two))
    again = run(cfg, workers=1, progress=False)
    assert again.resumed_tasks == len(listed) - 1
    assert all((one / n).read_bytes() == (two / n).read_bytes() for n in listed)
    assert validate_corpus(two) == []


# ----------------------------------------------------------------------- the config key


def test_store_is_a_strict_config_key_hashed_only_when_not_default(workspace):
    plain = load_config(world_config(workspace, "parquet", "k-plain", store="views"))
    (workspace / "k-none.yaml").write_text(CORPUS_CONFIG.format(fmt="parquet"))
    none = load_config(workspace / "k-none.yaml")
    world = load_config(world_config(workspace, "parquet", "k-world"))
    assert "store" not in plain.resolved() and plain.sha256() == none.sha256()
    assert world.resolved()["store"] == "world" and world.sha256() != none.sha256()
    with pytest.raises(ConfigError, match=r"key 'store' is 'worlds'; expected one of "
                                          r"'views', 'world'"):
        load_config(world_config(workspace, "parquet", "k-bad", store="worlds"))
    with pytest.raises(ConfigError, match="key 'store' must be str"):
        load_config(world_config(workspace, "parquet", "k-type", store=3))


def test_a_view_corpus_manifest_is_as_before(parquet_corpus):
    m = manifest_of(parquet_corpus[0])
    assert m["schema_version"] == "1.0" and "world" not in m and "store" not in m["config"]
    assert all("corpus_kind" not in read_shard(parquet_corpus[0] / s["path"])[1]
               for s in m["shards"])


# ----------------------------------------------------------------- manifest and validate


def test_the_json_schema_knows_the_kind(world_corpora, parquet_corpus):
    world = manifest_of(world_corpora["parquet"])
    views = manifest_of(parquet_corpus[0])
    assert schema_errors(world) == [] and schema_errors(views) == []
    no_block = {k: v for k, v in world.items() if k != "world"}
    assert any("'world' is a required property" in e for e in schema_errors(no_block))
    assert schema_errors({**views, "world": world["world"]})
    bad_store = json.loads(json.dumps(world))
    bad_store["config"]["store"] = "cloud"
    assert any(e.startswith("$.config.store:") for e in schema_errors(bad_store))
    no_rig = json.loads(json.dumps(world))
    del no_rig["world"]["rig"]["cameras"]
    assert any("'cameras' is a required property" in e for e in schema_errors(no_rig))


def test_validate_finds_a_shard_of_the_other_kind_and_a_wrong_version(world_corpora,
                                                                      parquet_corpus,
                                                                      tmp_path):
    folder = shutil.copytree(world_corpora["parquet"], tmp_path / "w")
    m = manifest_of(folder)
    views_shard = parquet_corpus[0] / manifest_of(parquet_corpus[0])["shards"][0]["path"]
    target = folder / m["shards"][0]["path"]
    shutil.copy(views_shard, target)
    m["shards"][0]["bytes"] = target.stat().st_size
    m["totals"]["bytes"] = sum(s["bytes"] for s in m["shards"])
    (folder / "manifest.json").write_text(json.dumps(m))
    for schema_only in (False, True):
        lines = validate_corpus(folder, schema_only=schema_only)
        assert any(f"{target}: kind: a views shard in a world corpus" in x for x in lines)
    m["schema_version"] = "1.0"
    (folder / "manifest.json").write_text(json.dumps(m))
    assert any("schema_version: manifest says '1.0'" in x and "'1.1' for world" in x
               for x in validate_corpus(folder, schema_only=True))


def test_validate_checks_a_world_shard_values(tmp_path):
    from mocap_pipeline.records import WorldClip
    from mocap_pipeline.shards import validate_shard, write_shard

    names = [f"j{i}" for i in range(17)]
    joints = np.zeros((5, 17, 3), np.float32)
    joints[3, 2, 1] = np.nan
    clip = WorldClip("s/a/b.npz#0-5", "s/a/b.npz", "s", "a", "b", "train", "male", "smplh",
                     50.0, "h36m17", joints)
    for suffix in ("parquet", "h5"):
        path = tmp_path / f"x.{suffix}"
        write_shard(path, [clip], joint_set="h36m17", joint_names=names)
        lines = validate_shard(path)
        assert len(lines) == 1 and "finite: joints_3d_world: non-finite values in 1 " \
            "frame(s)" in lines[0] and "frame 3" in lines[0]


def test_an_edited_world_joint_is_caught_by_the_content_checksum(world_corpora, tmp_path):
    """HDF5 rewrites its own Fletcher-32 checksum on an edit: the shard's content_sha256
    (which covers the world joints) is what catches it."""
    from mocap_pipeline.shards import validate_shard

    folder = world_corpora["hdf5"]
    src = folder / manifest_of(folder)["shards"][0]["path"]
    path = shutil.copy(src, tmp_path / "edited.h5")
    with h5py.File(path, "r+") as f:
        f["frames/joints_3d_world"][7, 3, 2] += np.float32(0.01)
    lines = validate_shard(path)
    assert len(lines) == 1 and "checksum: content sha256" in lines[0]


def test_a_reader_of_schema_1_0_only_refuses_a_world_shard_by_its_version(world_corpora):
    """The world shard says 1.1: a metadata check pinned to 1.0 fails on the version (not
    on a missing column)."""
    meta = read_shard(world_corpora["parquet"] / manifest_of(
        world_corpora["parquet"])["shards"][0]["path"])[1]
    assert meta["schema_version"] != "1.0"
    from mocap_pipeline.shards.schema import meta_problems

    assert meta_problems({**meta, "schema_version": "1.0"}) == [
        "metadata: schema_version '1.0' is not the supported '1.1' (of world shards)"]
    assert meta_problems({**meta, "corpus_kind": "cloud"})[0].startswith(
        "metadata: corpus_kind 'cloud'")


# ----------------------------------------------------------------------- the commands


@pytest.mark.parametrize("fmt", ["parquet", "hdf5"])
def test_validate_inspect_and_report_commands(world_corpora, fmt, capsys):
    folder = world_corpora[fmt]
    assert run_cli("validate", folder) == 0
    assert run_cli("validate", folder, "--schema-only") == 0
    capsys.readouterr()
    assert run_cli("inspect", folder) == 0
    text = capsys.readouterr().out
    m = manifest_of(folder)
    assert f"world corpus, {len(m['shards'])} shards, 13 sequences, " \
        f"{m['totals']['frames']} frames" in text
    assert "views are drawn at training time from the rig h36m (28 cameras)" in text
    assert "view" not in text.split("\n", 2)[2]      # no per-view figures in the tables
    assert run_cli("inspect", folder, "--json") == 0
    tables = json.loads(capsys.readouterr().out)
    assert tables["kind"] == "world" and tables["rig"]["cameras"] == 28
    assert tables["hours"] == pytest.approx(m["totals"]["frames"] / 50 / 3600)
    assert run_cli("report", folder, "--fresh-windows", "0") == 0
    stats = json.loads(capsys.readouterr().out)
    assert "fresh_views" not in stats  # asked for none
    clips = world_clips(folder)
    lengths = np.array([len(j) for j in clips.values()])
    assert stats["kind"] == "world" and stats["sequences"] == 13
    assert stats["sequence_seconds"]["p100"] == pytest.approx((lengths.max() - 1) / 50)
    heights = np.concatenate([j[:, 0, 2] for j in clips.values()])
    assert stats["root_height_m"]["p50"] == pytest.approx(np.median(heights), abs=1e-4)
    travel = [np.linalg.norm(np.diff(j[:, 0, :2].astype(np.float64), axis=0), axis=1).sum()
              for j in clips.values()]
    assert stats["root_travel_m"]["p100"] == pytest.approx(max(travel), abs=1e-4)
    assert not any(k in stats for k in ("root_depth_m", "root_u", "yaw_histogram",
                                        "frames_per_camera", "root_depth_vs_rig"))
    assert all(p["clip_cuts"] == 0 for p in stats["window_padding"].values())


def test_schema_command_writes_the_world_layout(tmp_path):
    from mocap_pipeline.shards import arrow_schema

    assert run_cli("schema", "--kind", "world", "--out", tmp_path / "j") == 0
    shard = json.loads((tmp_path / "j" / "shard.schema.json").read_text())
    assert shard["corpus_kind"] == "world" and shard["schema_version"] == "1.1"
    assert [c["name"] for c in shard["clip_columns"]] == [
        "clip_id", "relpath", "subset", "subject", "sequence", "split", "gender",
        "model_type", "fps", "num_frames", "joint_set"]
    assert shard["frame_arrays"] == [{"name": "joints_3d_world", "shape": ["T", 17, 3],
                                      "unit": "m", "optional": False}]
    assert run_cli("schema", "--kind", "world", "--format", "arrow", "--out",
                   tmp_path / "a") == 0
    written = pa.ipc.read_schema(pa.py_buffer((tmp_path / "a" / "shard.arrow-schema")
                                              .read_bytes()))
    assert written.equals(arrow_schema(17, False, kind="world"))
    assert written.names[-1] == "joints_3d_world" and not written.field(-1).nullable
    assert run_cli("schema", "--out", tmp_path / "v") == 0
    views = json.loads((tmp_path / "v" / "shard.schema.json").read_text())
    assert views["corpus_kind"] == "views" and views["schema_version"] == "1.0"


def test_report_page_and_previews_are_3d_only(world_corpora, tmp_path, capsys):
    pytest.importorskip("matplotlib")
    folder = world_corpora["parquet"]
    assert run_cli("report", folder, "--out", tmp_path / "page", "--previews", "2",
                   "--fresh-windows", "300",
                   "--plot", tmp_path / "overview.png") == 0
    page = (tmp_path / "page" / "index.html").read_text()
    assert '<p id="world">A world corpus' in page and "13 sequences" in page
    assert "no 2D previews" in page and "Window padding and root depth" not in page
    printed = capsys.readouterr().out
    fresh = json.loads(printed[:printed.rindex("}") + 1])["fresh_views"]  # the JSON printed
    assert fresh["windows"] == 300
    for rule, r in fresh["rules"].items():
        assert (f"<tr><td>{rule}</td><td class=\"num\">{100 * r['unplaced_share']:.1f} %</td>"
                in page)
    figures = sorted(p.name for p in (tmp_path / "page" / "figures").iterdir())
    assert figures == ["lengths.png", "paths.png", "splits.png"]
    assert len(list((tmp_path / "page" / "previews").glob("*.png"))) == 2
    assert '<table id="window-padding">' in page and "root-depth-ranges" not in page
    assert (tmp_path / "overview.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("fmt", ["parquet", "hdf5"])
def test_preview_draws_the_world_skeleton_and_the_root_path(world_corpora, fmt, tmp_path):
    pytest.importorskip("matplotlib")
    from mocap_pipeline.report.preview import WorldClipView, load_clips, world_still_figure

    folder = world_corpora[fmt]
    clip_id = "CMU/01/01_01_poses.npz#0-151"
    view = load_clips(folder, [clip_id])[clip_id]
    assert isinstance(view, WorldClipView)
    assert np.array_equal(view.joints_3d, world_clips(folder)["CMU/01/01_01_poses.npz"])
    fig = world_still_figure(view, 3)
    spatial = [ax for ax in fig.axes if ax.name == "3d"]
    assert len(spatial) == 3 and spatial[0].get_zlabel() == "z (m, up)"
    top = [ax for ax in fig.axes if ax.name != "3d"][0]
    path = top.lines[0].get_xydata()
    assert np.allclose(path, view.joints_3d[:, 0, :2], atol=1e-6)
    # the first panel's right-side joints (its last line) are the stored world points of
    # frame 0 as they are (x, y, z up: no camera-frame swap)
    right = [j for j, n in enumerate(view.names) if n.startswith("right_")]
    drawn = np.asarray(spatial[0].lines[-1].get_data_3d()).T
    assert np.allclose(drawn, view.joints_3d[0, right], atol=1e-6)
    for suffix in ("png", "gif"):
        out = tmp_path / f"clip.{suffix}"
        assert run_cli("preview", folder, "--clip", clip_id, "--out", out,
                       "--frames", "3") == 0
        assert out.stat().st_size > 1000


@pytest.mark.parametrize("fmt", ["parquet", "hdf5"])
def test_export_amass_is_the_authors_layout(world_corpora, fmt, tmp_path):
    folder = world_corpora[fmt]
    out = tmp_path / "amass"
    assert run_cli("export", folder, "--format", "amass", "--output", out) == 0
    clips = raw_world_clips(folder)
    subsets = {rel.split("/")[0] for rel in clips}
    assert sorted(p.stem for p in out.glob("*.npz")) == sorted(subsets)
    seen = 0
    for path in out.glob("*.npz"):
        # as their loader opens it, and as our restricted unpickler does
        data = np.load(path, allow_pickle=True)["positions_3d"].item()
        assert read_npz_object(path, "positions_3d").keys() == data.keys()
        for subject, sequences in data.items():
            for sequence, entry in sequences.items():
                rel = f"{path.stem}/{subject}/{sequence}.npz"
                assert entry["frame_rate"] == 50.0
                assert entry["positions_3d"].dtype == np.float32
                assert np.array_equal(entry["positions_3d"], clips[rel])
                seen += 1
    assert seen == len(clips) == 13
    assert "01_01_poses" in np.load(out / "CMU.npz", allow_pickle=True)[
        "positions_3d"].item()["01"]
    index = json.loads((out / "export.json").read_text())
    assert index["format"] == "amass" and index["clips"] == 13


def test_export_npz_of_a_world_corpus(world_corpora, tmp_path):
    folder = world_corpora["hdf5"]
    out = tmp_path / "npz"
    assert run_cli("export", folder, "--format", "npz", "--output", out, "--split",
                   "train") == 0
    d = np.load(out / "train.npz")
    assert "joints_2d" not in d and "R" not in d
    clips = raw_world_clips(folder)
    o = d["clip_offsets"]
    for i, rel in enumerate(d["relpath"]):
        assert np.array_equal(d["joints_3d_world"][o[i]:o[i + 1]], clips[rel])
    assert len(d["relpath"]) == manifest_of(folder)["totals"]["per_split"]["train"]["clips"]


# ------------------------------------------------------------- readers of stored views


def without_notes(err: str) -> str:
    """stderr without the lines a command says before it works (the synthetic-data note:
    ``note: ...``, ``uplift: note: ...``; the recipe ``uplift: recipe: ...``), stripped."""
    return "\n".join(line for line in err.strip().splitlines()
                     if not line.startswith(("note: ", "uplift: note: ", "uplift: recipe: ")))


def test_readers_of_stored_views_refuse_a_world_corpus_in_one_line(world_corpora,
                                                                   parquet_corpus,
                                                                   tmp_path, capsys):
    from uplift.cli import main as uplift_main
    from uplift.evaluate import corpus_sequences

    folder = world_corpora["parquet"]
    where = f"{folder / 'manifest.json'}: a world corpus (config store: world) has no " \
        "stored views"

    def one_line(error: BaseException) -> None:
        assert str(error).startswith(where) and "\n" not in str(error)
        assert "views='fresh'" in str(error)

    for attempt in (lambda: Corpus(folder, "train"),
                    lambda: PoseWindows(Corpus(folder, "train", world=True), SPEC),
                    lambda: make_loader(folder, "train", SPEC),
                    lambda: corpus_sequences(folder, "train")):
        with pytest.raises(ConfigError) as caught:
            attempt()
        one_line(caught.value)
    capsys.readouterr()
    # the stored-views recipe refuses; the shipped default (amass_351, fresh views) would
    # train a paper-sized model here
    assert uplift_main(["train", "--corpus", str(folder), "--out", str(tmp_path / "t"),
                        "--set", "views=stored"]) == 2
    err = without_notes(capsys.readouterr().err)
    assert err.startswith(f"uplift: error: {where}") and "\n" not in err
    assert run_cli("export", folder, "--format", "videopose3d", "--output",
                   tmp_path / "vp") == 2
    err = without_notes(capsys.readouterr().err)
    assert "a world corpus (config store: world) has no views" in err and "\n" not in err
    assert "--format amass" in err and not (tmp_path / "vp").exists()
    assert run_cli("export", parquet_corpus[0], "--format", "amass", "--output",
                   tmp_path / "am") == 2
    err = without_notes(capsys.readouterr().err)
    assert "this is a view corpus" in err and "\n" not in err


# ------------------------------------------------------------------- the loader's views


@pytest.mark.parametrize("fmt", ["parquet", "hdf5"])
def test_fresh_views_of_whole_sequences(world_corpora, fmt):
    folder = world_corpora[fmt]
    ds = PoseWindows(Corpus(folder, None, world=True), SPEC, seed=4, views="fresh",
                     flip="random")
    clips = world_clips(folder)
    assert len(ds) == sum(len(j) for j in clips.values())  # a centre on every frame
    ds.set_epoch(1)
    rng = np.random.default_rng(2)
    idx = np.unique(np.r_[rng.integers(0, len(ds), 50), ds._starts[:-1], ds._starts[1:] - 1])
    batch = ds.batch(idx)
    rig = load_rig("h36m")
    read = {}
    for k, i in enumerate(idx.tolist()):
        sample = ds[i]
        for key, value in sample.items():
            assert torch.equal(value, batch[key][k]), key
        si, ci, centre = ds.locate(i)
        path = ds.corpus.shards[si].path
        read.setdefault(path, read_shard(path)[0])
        clip = read[path][int(ds.corpus.shards[si].clip_ids[ci])]
        camera = rig.cameras[int(sample["view_camera"])]
        n = clip.num_frames
        placement = Placement(camera, float(sample["view_yaw_rad"]),
                              sample["view_offset_m"].numpy(), 0, n)
        j3d, _ = project_view(clip.joints_3d_world.astype(np.float64), placement)
        grid = [centre + o for o in range(-40, 41, 2)]  # the authors' edge padding:
        inside = [g for g in grid if 0 <= g < n]        # first / last in-range grid frame
        frames = [min(max(g, inside[0]), inside[-1]) for g in grid]
        root = j3d[frames, 0].astype(np.float32)
        want = root * np.float32(-1 if bool(sample["flipped"]) else 1) ** np.array(
            [1, 0, 0], np.float32)
        assert torch.allclose(sample["root_3d"], torch.from_numpy(want), atol=1e-6)
        assert not bool(sample["view_unplaced"])  # the demo's short motions always fit
    epoch2 = ds.batch(idx[:10])
    ds.set_epoch(2)
    assert not torch.equal(ds.batch(idx[:10])["view_camera"], epoch2["view_camera"]) or \
        not torch.equal(ds.batch(idx[:10])["view_yaw_rad"], epoch2["view_yaw_rad"])


def test_a_window_no_attempt_places_is_flagged_and_keeps_a_view(world_corpora):
    """A world corpus has no stored view to fall back to: a window no in_view candidate
    fits (root depths of 0.2-0.5 m: nothing fits) takes its least-violating candidate, is
    flagged, and is still a view of the rig (finite 2D, a rig camera, its samples equal)."""
    folder = world_corpora["parquet"]
    ds = PoseWindows(Corpus(folder, None, world=True), SPEC, seed=9, views="fresh",
                     view_root_depth_m=(0.2, 0.5))
    idx = np.arange(0, len(ds), 37)
    batch = ds.batch(idx)
    assert bool(batch["view_unplaced"].all())
    cameras = batch["view_camera"].numpy()
    assert cameras.min() >= 0 and cameras.max() < 28 and len(set(cameras.tolist())) >= 8
    assert torch.isfinite(batch["pose_2d"]).all() and torch.isfinite(batch["pose_3d"]).all()
    for k, i in enumerate(idx[:5].tolist()):
        sample = ds[i]
        for key, value in sample.items():
            assert torch.equal(value, batch[key][k]), key
    placed = PoseWindows(Corpus(folder, None, world=True), SPEC, seed=9, views="fresh")
    assert not bool(placed.batch(idx)["view_unplaced"].any())  # the rig's own range fits


def padding_by_loop(lengths, starts, stops, n: int) -> tuple[float, float]:
    """(padding beyond the sequences' ends, padding at cuts) as shares of all window
    frames, counting every frame of every window of N frames centred on each clip frame:
    a frame outside its clip is padding; it is at a cut when it is inside the sequence."""
    ends = cuts = total = 0
    half = (n - 1) // 2
    for t_total, a, b in zip(lengths, starts, stops, strict=True):
        for centre in range(a, b):
            for f in range(centre - half, centre + half + 1):
                total += 1
                if a <= f < b:
                    continue
                if 0 <= f < t_total:
                    cuts += 1
                else:
                    ends += 1
    return ends / total, cuts / total


def test_world_windows_pad_only_at_the_sequences_ends(world_corpora, placed_corpus, capsys):
    """Against a view corpus cut into clips of 60 frames: its windows pad at cuts too;
    the world corpus's padding is what the whole sequences' ends force, counted by a loop
    over every window, and is the same as the loader's windows clamp."""
    world, cut = world_corpora["parquet"], placed_corpus
    assert run_cli("report", world) == 0
    w_stats = json.loads(capsys.readouterr().out)
    assert run_cli("report", cut) == 0
    c_stats = json.loads(capsys.readouterr().out)
    lengths = {rel: len(j) for rel, j in world_clips(world).items()}
    spans = [(c.relpath, c.placement["frame_start"], c.placement["frame_stop"])
             for s in manifest_of(cut)["shards"] for c in read_shard(cut / s["path"])[0]]
    for n in (81, 351):
        ends, cuts = padding_by_loop(list(lengths.values()), [0] * len(lengths),
                                     list(lengths.values()), n)
        assert cuts == 0
        assert w_stats["window_padding"][str(n)]["clip_cuts"] == 0
        assert w_stats["window_padding"][str(n)]["sequence_ends"] == pytest.approx(ends,
                                                                                   abs=1e-6)
        c_ends, c_cuts = padding_by_loop([lengths[r] for r, _, _ in spans],
                                         [a for _, a, _ in spans], [b for _, _, b in spans], n)
        assert c_cuts > 0.05
        assert c_stats["window_padding"][str(n)]["clip_cuts"] == pytest.approx(c_cuts,
                                                                               abs=1e-6)
        # the loader's windows (stride 1) clamp exactly the frames the loop calls padding
        ds = PoseWindows(Corpus(world, None, world=True), WindowSpec(n, 1, (1,)),
                         train=False, views="fresh")
        padded = total = 0
        for i in range(len(ds)):        # the loader's own clamping (window_indices)
            si, ci, centre = ds.locate(i)
            grid, frames = window_indices(centre, int(ds.corpus.shards[si].lengths[ci]),
                                          ds.spec)
            padded += int((grid != frames).sum())
            total += len(grid)
        assert padded / total == pytest.approx(ends, abs=1e-12)
        assert len(ds) == sum(lengths.values())


# ----------------------------------------------------------------- demo and shipped config


def test_init_config_writes_the_shipped_world_config(tmp_path, monkeypatch):
    assert run_cli("init-config", "amass_h36m_world", "--output", tmp_path / "w.yaml") == 0
    for var in ("AMASS_ROOT", "BODY_MODELS", "CORPUS_OUT", "H36M_REGRESSOR"):
        monkeypatch.setenv(var, str(tmp_path / var.lower()))
    cfg = load_config(tmp_path / "w.yaml")
    assert cfg.store == "world" and cfg.rig == "h36m" and cfg.splits == "uplift_paper"
    assert cfg.placement.method == "view" and cfg.fps == 50.0


def test_the_demo_world_config(tmp_path):
    from mocap_pipeline.cli.making import demo_config_text

    for long, folder in ((False, "corpus_world"), (True, "corpus_long_world")):
        text = demo_config_text("hdf5", long, world=True)
        (tmp_path / "d.yaml").write_text(text)
        cfg = load_config(tmp_path / "d.yaml")
        assert cfg.store == "world" and cfg.format == "hdf5"
        assert Path(cfg.output) == tmp_path / folder
    # the view demo's config is the one it always was (its corpus keeps its bytes)
    assert "store" not in demo_config_text("parquet", True)
    assert demo_config_text("parquet", True, method="region").count("method: region") == 1


@pytest.mark.slow
def test_demo_long_world_prints_the_padding_of_the_three_kinds(tmp_path, capsys):
    assert run_cli("demo", "--output", tmp_path, "--long", "--world") == 0
    out = capsys.readouterr().out
    rows = {line.split("N = 81")[0].strip(): line for line in out.splitlines()
            if line.startswith("  ") and "N = 81: cuts" in line}
    assert set(rows) == {"world corpus", "views, view rule", "views, region rule"}
    assert rows["world corpus"].count("cuts  0.0 %") == 2
    assert "cuts  0.0 %" not in rows["views, region rule"]


# ------------------------------------------------------------- training on a world corpus

TINY_MODEL = dict(d_joint=8, d_temp=16, spatial_blocks=1, temporal_blocks=1, heads=2,
                  drop_path=0.0)


def test_fresh_validation_scores_each_window_once_through_its_fixed_view(world_corpora):
    """A world corpus has no stored views: validation draws one view per window (pass 0,
    the recipe's seed). Oracle: every val window's sample, the model run on it and the
    root-aligned joint error averaged by hand; the same score on every call."""
    folder = world_corpora["parquet"]
    spec = WindowSpec(25, 2, (4,))
    val = FreshValidationSet(folder, "val", spec, 4, seed=3, view_rule="in_view")
    lengths = [len(j) for r, j in world_clips(folder).items()
               if next(i for i in manifest_of(folder)["inputs"]
                       if i["relpath"] == r)["split"] == "val"]
    assert len(val) == sum(-(-n // 4) for n in lengths) > 0  # a centre every 4th frame
    torch.manual_seed(0)
    model = UpliftUpsample(ModelConfig(tokens=spec.tokens, num_joints=17, **TINY_MODEL)).eval()
    got = val.score(model, flip_average=False, batch_size=7)
    ds = PoseWindows(Corpus(folder, "val", world=True), WindowSpec(25, 2, (4,), 4),
                     train=False, centre_stride=4, seed=3, views="fresh")
    errors = []
    every = ds.batch(np.arange(len(ds)))  # (the batch equals ds[i] row by row: tested above)
    with torch.no_grad():
        for i in range(len(ds)):
            s = {k: v[i] for k, v in every.items()}
            _, centre = model(s["pose_2d"][None], s["keyframe_mask"][None])
            pred = centre[0].numpy().astype(np.float64)
            gt = s["pose_3d"][6].numpy().astype(np.float64)  # the centre of 13 tokens
            errors.append(np.linalg.norm((pred - pred[0]) - (gt - gt[0]), axis=1).mean())
    assert got["mpjpe_mm"] == pytest.approx(1000 * np.mean(errors), rel=1e-5)
    assert val.score(model, flip_average=False, batch_size=64) == pytest.approx(got)
    two = FreshValidationSet(folder, "val", WindowSpec(25, 2, (4, 8)), 4, seed=3,
                             view_rule="authors")
    counts = [len(idx) for _, idx in two.by_stride]
    assert sum(counts) == len(val) and min(counts) > 0.3 * len(val)
    for ds, idx in two.by_stride:  # key-frames every s_in frames of the sequence's grid
        b = ds.batch(idx[:5])
        s_in = ds.spec.eval_stride
        assert (b["in_stride"] == s_in).all()
        grid = b["frame"][:, None] + torch.arange(-6, 7) * 2  # 13 tokens, s_out 2
        assert torch.equal(b["keyframe_mask"], grid % s_in == 0)


@pytest.mark.parametrize("depth_m", [(), (3.0, 4.5)], ids=["rig's range", "3-4.5 m"])
def test_uplift_train_on_a_world_corpus_validates_on_fresh_views(world_corpora, tmp_path,
                                                                 depth_m):
    """The run's validation score is the fresh validation set's, with the recipe's
    view_root_depth_m (none: the rig's own range)."""
    folder = world_corpora["parquet"]
    cfg = TrainConfig(frames=9, out_stride=2, in_strides=(4,), batch_size=8,
                      steps_per_epoch=3, epochs=1, centre_stride=5, val_centre_stride=8,
                      device="cpu", views="fresh", model=ModelConfig(**TINY_MODEL),
                      view_root_depth_m=depth_m)
    notes = []
    history = train(folder, tmp_path / "run", cfg, note=notes.append)
    assert history[-1]["steps"] == 3 and history[-1]["view_rows"] == 3 * 8
    assert np.isfinite(history[-1]["mpjpe_mm"])
    assert any("world corpus" in n and "in_view rule" in n for n in notes)
    val = FreshValidationSet(folder, "val", cfg.spec(), 8, seed=0, view_rule="in_view",
                             view_root_depth_m=depth_m or None)
    for ds, _ in val.by_stride:   # the range the views were drawn in
        lo, hi = depth_m or rig_depth_range(ds.views.rig)
        depths = ds.batch(np.arange(len(ds)))["view_root_depth_m"].numpy()
        assert ds.views.rule.root_depth_m == (lo, hi) and depths.min() >= lo - 1e-5
    best = torch.load(tmp_path / "run" / "best.pt", weights_only=True)
    model = UpliftUpsample(ModelConfig(**best["model_config"]))
    model.load_state_dict(best["model"])
    assert val.score(model, cfg.val_flip)["mpjpe_mm"] == pytest.approx(
        history[-1]["mpjpe_mm"], rel=1e-6)


def test_the_report_shows_the_views_training_draws(world_corpora):
    """world_statistics' fresh_views against the same windows' batch counted by hand: the
    share of unplaced windows, centre root depths (camera z of root_3d) against the rig's
    own range, and key-frame joints whose pixels leave the image."""
    folder = world_corpora["hdf5"]
    spec = WindowSpec(351, 5, (5, 10, 20))  # the report's (the AMASS recipe's) windows
    got = sample_fresh_views(folder, spec=spec, max_windows=10**6, seed=5)
    rig = load_rig("h36m")
    lo, hi = rig_depth_range(rig)
    assert got["rig_range_m"] == pytest.approx([lo, hi], abs=1e-4)
    for rule in ("in_view", "authors"):
        ds = PoseWindows(Corpus(folder, None, world=True), spec, seed=5, views="fresh",
                         view_rule=rule)
        b = ds.batch(np.arange(len(ds)))
        r = got["rules"][rule]
        assert got["windows"] == len(ds)
        assert r["unplaced_share"] == pytest.approx(float(b["view_unplaced"].float().mean()),
                                                     abs=1e-6)
        depth = b["root_3d"][:, 35, 2].numpy()
        assert r["root_depth"]["inside"] == pytest.approx(((depth >= lo) & (depth <= hi)).mean(),
                                                          abs=1e-4)
        assert r["root_depth"]["percentiles_m"][50] == pytest.approx(np.median(depth), abs=2e-3)
        w, h = b["camera"][:, 4, None, None].numpy(), b["camera"][:, 5, None, None].numpy()
        px = (b["pose_2d"][..., 0].numpy() + 1) * w / 2
        py = (b["pose_2d"][..., 1].numpy() + h / w) * w / 2
        keys = b["keyframe_mask"].numpy()[:, :, None]
        off = ((px < 0) | (px > w) | (py < 0) | (py > h)) & keys
        assert r["joints_off_image_share"] == pytest.approx(off.sum() / (keys.sum() * 17),
                                                            abs=1e-5)
    assert got["rules"]["authors"]["joints_off_image_share"] > 0  # theirs keeps them
    assert 0 < got["rules"]["in_view"]["unplaced_share"] < 0.5  # 7 s windows of short motions
