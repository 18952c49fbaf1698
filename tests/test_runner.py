"""The runner end to end: determinism across backends, crash safety, resume, bad input,
corruption, and the command line."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from mocap_pipeline.cli import main
from mocap_pipeline.config import load_config
from mocap_pipeline.errors import BadInput, ConfigError
from mocap_pipeline.runner import plan, run
from mocap_pipeline.shards import (
    IN_PROGRESS,
    manifest_schema,
    read_shard,
    schema_errors,
    validate_corpus,
)
from mocap_pipeline.sources.amass import list_archive, read_motion
from mocap_pipeline.synthetic import make_motion


def config(ws: Path, out: str, fmt: str = "parquet", **over):
    return load_config(ws / f"{fmt}.yaml", output=str(ws / out), **over)


def tree_digest(folder: Path) -> dict:
    """sha256 of every shard, and the manifest without the run's locations."""
    out = {p.name: hashlib.sha256(p.read_bytes()).hexdigest()
           for p in sorted(folder.glob("shard-*"))}
    m = json.loads((folder / "manifest.json").read_text())
    for key in ("input", "output", "body_models"):
        m["config"].pop(key)
    out["manifest"] = m
    return out


@pytest.fixture(scope="module")
def reference(parquet_corpus):
    return parquet_corpus


def test_reference_run_accounts_for_every_input(reference, workspace):
    out, result = reference
    m = result.manifest
    npz = sorted(p.relative_to(workspace / "amass").as_posix()
                 for p in (workspace / "amass").rglob("*.npz"))
    assert [i["relpath"] for i in m["inputs"]] == npz
    assert m["totals"]["inputs_ok"] + m["totals"]["inputs_skipped"] == len(npz)
    assert all(i["reason"] for i in m["inputs"] if i["status"] == "skipped")
    assert len(m["shards"]) >= 2  # small shard_frames: several tasks
    assert schema_errors(m) == []
    assert validate_corpus(out) == []
    # every shard's clips are the manifest's, and the 2D joints lie inside the image margin
    for s in m["shards"]:
        clips, meta = read_shard(out / s["path"])
        assert meta["joint_set"] == "h36m17" and len(clips) == s["clips"]
        for c in clips:
            u = c.joints_2d[..., 0]
            assert (u >= 10).all() and (u <= c.camera["width"] - 10).all()
            assert (c.joints_3d_camera[..., 2] > 0.5).all()


def test_manifest_schema_errors_name_the_keys(reference):
    m = reference[1].manifest
    assert manifest_schema()["$schema"].endswith("2020-12/schema")
    broken = json.loads(json.dumps(m))
    broken["inputs"][0]["status"] = "maybe"
    del broken["shards"][0]["sha256"]
    problems = schema_errors(broken)
    assert len(problems) == 2
    assert problems[0].startswith("$.inputs[0].status: 'maybe' is not one of")
    assert problems[1].startswith("$.shards[0]: 'sha256' is a required property")


def frames_at_50hz(path: Path, views: int) -> int:
    """Oracle for a file's output frames: read the motion, count the sample times k / 50 s
    that fall within its duration (T - 1) / fps by a loop, times the views; 0 for files
    that are not motions or unreadable."""
    try:
        motion = read_motion(path, path.parents[2])
    except BadInput:
        return 0
    fps = round(motion.fps)  # 120.00004577636719 stands for 120 Hz
    count = 0
    while count * fps <= (len(motion.poses) - 1) * 50:  # integers: k / 50 <= (T - 1) / fps
        count += 1
    return count * views


def test_plan_groups_sorted_inputs_by_their_real_frames(workspace):
    """Tasks are consecutive runs of the sorted inputs, each closed once it reaches about
    shard_frames output frames, measured by reading the files (frames_at_50hz); header
    estimates may differ by about a frame per view and file."""
    cfg = config(workspace, "unused")
    tasks = plan(cfg)
    flat = [r for t in tasks for r in t.relpaths]
    assert flat == sorted(flat) == list_archive(workspace / "amass")
    assert len(tasks) >= 3
    views = cfg.views_per_sequence
    for t in tasks:
        real = [frames_at_50hz(workspace / "amass" / r, views) for r in t.relpaths]
        slack = 2 * views * len(real)
        assert abs(t.estimated_frames - sum(real)) <= slack, (t.relpaths, real)
        if t is not tasks[-1]:
            assert sum(real) >= cfg.shard_frames - slack
            assert sum(real[:-1]) < cfg.shard_frames + slack


def test_two_workers_give_identical_bytes(reference, workspace):
    cfg = config(workspace, "w2")
    run(cfg, workers=2, progress=False)
    assert tree_digest(Path(cfg.output)) == tree_digest(reference[0])


@pytest.mark.slow
def test_dask_local_cluster_gives_identical_bytes(reference, workspace):
    distributed = pytest.importorskip("distributed")
    cfg = config(workspace, "dask")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", dashboard_address=None) as cluster:
        run(cfg, backend="dask", scheduler=cluster.scheduler_address, progress=False)
    assert tree_digest(Path(cfg.output)) == tree_digest(reference[0])


def test_resume_skips_done_tasks_and_redoes_damaged_ones(reference, workspace):
    out = workspace / "resume"
    shutil.copytree(reference[0], out)
    cfg = config(workspace, "resume")
    again = run(cfg, progress=False)
    assert again.resumed_tasks == len(again.manifest["shards"])
    victim = out / again.manifest["shards"][0]["path"]
    victim.write_bytes(victim.read_bytes()[:100])  # damaged: must be redone
    third = run(cfg, progress=False)
    assert third.resumed_tasks == len(third.manifest["shards"]) - 1
    assert tree_digest(out) == tree_digest(reference[0])
    forced = run(cfg, force=True, progress=False)
    assert forced.resumed_tasks == 0 and tree_digest(out) == tree_digest(reference[0])


def test_config_change_invalidates_resume(reference, workspace):
    out = workspace / "changed"
    shutil.copytree(reference[0], out)
    cfg = load_config(workspace / "parquet.yaml", output=str(out))
    cfg.seed = 8
    with pytest.raises(ConfigError, match="holds a corpus made from another config"):
        run(cfg, progress=False)
    result = run(cfg, progress=False, overwrite=True)
    assert result.resumed_tasks == 0
    assert tree_digest(out) != tree_digest(reference[0])


def _start_cli(args: list[str]) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "mocap_pipeline.cli", *args],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            start_new_session=True)


def _no_partial_shards(out: Path) -> None:
    """Any shard visible under its final name is complete and readable."""
    for p in out.glob("shard-*"):
        read_shard(p)


@pytest.fixture(scope="module")
def small_shards(workspace, tmp_path_factory):
    """(config path, finished run) of four subsets of the demo archive in shards of 400
    frames: several short tasks, so a kill finds some done and some not."""
    root = tmp_path_factory.mktemp("small")
    for subset in ("CMU", "KIT", "SFU", "Transitions_mocap"):
        shutil.copytree(workspace / "amass" / subset, root / "amass" / subset)
    cfg_path = root / "small-shards.yaml"
    cfg_path.write_text((workspace / "parquet.yaml").read_text()
                        .replace("shard_frames: 1500", "shard_frames: 400")
                        .replace("input: amass", f"input: {root / 'amass'}")
                        .replace("body_models: models", f"body_models: {workspace / 'models'}"))
    return cfg_path, run(load_config(cfg_path, output=str(root / "ref-small")),
                         progress=False)


@pytest.mark.slow
@pytest.mark.parametrize("victim", ["parent", "workers"])
def test_killed_run_resumes_to_identical_output(workspace, small_shards, victim):
    """SIGKILL part-way (the whole process group, or only the worker processes); no partial
    shard is ever visible, and the rerun resumes the finished tasks and redoes the rest."""
    cfg_path, ref = small_shards
    total = len(plan(load_config(cfg_path)))
    out = cfg_path.parent / f"killed-{victim}"
    args = ["run", str(cfg_path), "--output", str(out), "--workers", "2", "--no-progress"]
    proc = _start_cli(args)
    deadline = time.time() + 120
    while time.time() < deadline and not list((out / "parts").glob("shard-*.json")):
        time.sleep(0.02)
    if victim == "parent":
        os.killpg(proc.pid, signal.SIGKILL)  # parent and its workers, mid-run
    else:
        kids = subprocess.run(["pgrep", "-P", str(proc.pid)], capture_output=True, text=True)
        for pid in kids.stdout.split():
            os.kill(int(pid), signal.SIGKILL)
    proc.wait(timeout=60)
    assert proc.returncode != 0 and not (out / "manifest.json").exists()
    assert (out / IN_PROGRESS).is_file()  # readers can tell the run did not finish
    _no_partial_shards(out)
    rerun = _start_cli(args)
    output, _ = rerun.communicate(timeout=300)
    text = output.decode()
    assert rerun.returncode == 0, text
    resumed = text.count("(resumed)")
    assert 1 <= resumed < total, text
    assert tree_digest(out) == tree_digest(Path(ref.manifest_path).parent)
    assert not (out / IN_PROGRESS).exists()


def test_bad_inputs_are_all_accounted_for_and_strict_fails(workspace, tmp_path):
    arch = tmp_path / "amass"
    shutil.copytree(workspace / "amass", arch)
    mo = make_motion("walk", fps=60.0, seconds=3.0, seed=3)
    mo["trans"][:, 2] += 40.0  # 40 m up in the air: no camera can see it
    np.savez(arch / "CMU" / "01" / "flying_poses.npz", poses=mo["poses"], trans=mo["trans"],
             betas=np.zeros(16), gender=np.array("male"), mocap_framerate=np.array(60.0))
    np.savez(arch / "CMU" / "01" / "slow_poses.npz", poses=mo["poses"], trans=mo["trans"],
             betas=np.zeros(16), gender=np.array("male"), mocap_framerate=np.array(20.0))
    out = tmp_path / "out"
    code = main(["run", str(workspace / "parquet.yaml"), "--input", str(arch), "--output",
                 str(out), "--strict", "--no-progress"])
    assert code == 1
    m = json.loads((out / "manifest.json").read_text())
    by = {i["relpath"]: i for i in m["inputs"]}
    assert len(by) == len(list(arch.rglob("*.npz")))
    assert "fits a camera" in by["CMU/01/flying_poses.npz"]["reason"]
    assert "below the target" in by["CMU/01/slow_poses.npz"]["reason"]
    assert by["CMU/02/02_02_poses.npz"]["status"] == "skipped"
    assert main(["validate", str(out)]) == 0
    assert main(["run", str(workspace / "parquet.yaml"), "--input", str(arch), "--output",
                 str(out), "--no-progress"]) == 0  # not strict: skips are reported, exit 0


def test_fps_overrides_set_the_source_rate_of_a_run(workspace, tmp_path):
    """Three 241-frame files stored as 120 Hz, with ``fps_overrides: {CMU: 100,
    CMU/01/stand_poses.npz: 60}`` (the longest matching key wins): the run takes them as
    60, 100 and 120 Hz (KIT: no key), so they last 240 / fps s and give 240 / fps * 50 + 1
    = 201, 121 and 101 frames at 50 Hz. The manifest records each source_fps with the 241
    source frames, and the shards hold those frames."""
    import pyarrow.parquet as pq

    arch = tmp_path / "amass"
    mo = make_motion("stand", fps=120.0, seconds=2.0, seed=4)
    assert len(mo["poses"]) == 241
    expected = {"CMU/01/stand_poses.npz": (60.0, 201), "CMU/02/stand_poses.npz": (100.0, 121),
                "KIT/3/stand_poses.npz": (120.0, 101)}
    for relpath in expected:
        (arch / relpath).parent.mkdir(parents=True)
        np.savez(arch / relpath, poses=mo["poses"], trans=mo["trans"], betas=np.zeros(16),
                 gender=np.array("female"), mocap_framerate=np.array(120.0))
    (tmp_path / "cfg.yaml").write_text(
        (workspace / "parquet.yaml").read_text()
        .replace("input: amass", f"input: {arch}")
        .replace("body_models: models", f"body_models: {workspace / 'models'}")
        .replace("views_per_sequence: 2", "views_per_sequence: 1")
        + "fps_overrides: {CMU: 100.0, CMU/01/stand_poses.npz: 60.0}\n")
    out = tmp_path / "out"
    run(load_config(tmp_path / "cfg.yaml", output=str(out)), progress=False)
    manifest = json.loads((out / "manifest.json").read_text())
    got = {i["relpath"]: (i["status"], i["source_fps"], i["source_frames"], i["clips"],
                          i["frames"]) for i in manifest["inputs"]}
    assert got == {rel: ("ok", fps, 241, 1, frames) for rel, (fps, frames) in expected.items()}
    rows = [row for shard in manifest["shards"] for row in pq.read_table(
        out / shard["path"], columns=["relpath", "num_frames", "fps"]).to_pylist()]
    assert sorted((r["relpath"], r["num_frames"], r["fps"]) for r in rows) == [
        (rel, frames, 50.0) for rel, (_, frames) in sorted(expected.items())]


def test_missing_body_model_is_a_skip_naming_the_fix(workspace, tmp_path):
    models = tmp_path / "models"
    shutil.copytree(workspace / "models", models)
    shutil.rmtree(models / "smplh" / "female")
    out = tmp_path / "out"
    assert main(["run", str(workspace / "parquet.yaml"), "--body-models", str(models),
                 "--output", str(out), "--no-progress"]) == 0
    m = json.loads((out / "manifest.json").read_text())
    reasons = [i["reason"] for i in m["inputs"] if i["status"] == "skipped"]
    assert any("no smplh model for gender 'female'" in r for r in reasons)


@pytest.mark.parametrize("damage", ["flip", "truncate", "delete", "extra"])
def test_validate_names_the_damaged_shard(reference, workspace, tmp_path, damage, capsys):
    out = tmp_path / "c"
    shutil.copytree(reference[0], out)
    shard = out / reference[1].manifest["shards"][-1]["path"]
    raw = bytearray(shard.read_bytes())
    if damage == "flip":
        raw[len(raw) // 2] ^= 0xFF
        shard.write_bytes(bytes(raw))
    elif damage == "truncate":
        shard.write_bytes(bytes(raw[: len(raw) // 3]))
    elif damage == "delete":
        shard.unlink()
    else:
        (out / "shard-99999.parquet").write_bytes(bytes(raw))
    assert main(["validate", str(out)]) == 1
    printed = capsys.readouterr().out
    name = "shard-99999.parquet" if damage == "extra" else shard.name
    assert name in printed


def test_hdf5_corpus_and_inspect(workspace, capsys):
    cfg = config(workspace, "h5", fmt="hdf5")
    result = run(cfg, progress=False)
    assert all(s["format"] == "hdf5" for s in result.manifest["shards"])
    assert validate_corpus(cfg.output) == []
    assert main(["inspect", cfg.output]) == 0
    text = capsys.readouterr().out
    assert "ACCAD" in text and "val" in text


def test_config_errors_exit_2(workspace, tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text((workspace / "parquet.yaml").read_text() + "views_per_sequnce: 3\n")
    assert main(["run", str(bad)]) == 2
    assert "unknown key(s) views_per_sequnce" in capsys.readouterr().err
    bad.write_text((workspace / "parquet.yaml").read_text().replace("fps: 50.0", "fps: fast"))
    assert main(["run", str(bad)]) == 2
    assert "key 'fps' must be float" in capsys.readouterr().err


def test_placement_statistics_on_the_demo_archive(reference):
    """Every projected joint of the demo corpus is inside the image margin, and the root
    depths lie within the range the H36M rig's region allows."""
    from mocap_pipeline.cameras import Camera, load_rig

    out, result = reference
    rig = load_rig("h36m")
    margin, slack = 10.0, 1.0  # the config's placement.margin_px and root_slack_m
    lo, hi = rig.region.lo_m - slack, rig.region.hi_m + slack
    corners = np.array([[x, y, 1.0] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])])
    dists = np.linalg.norm(corners[None] - np.array([c.centre_m for c in rig.cameras])[:, None],
                           axis=-1)
    depth_range = (dists.min() - 1.0, dists.max() + 1.0)
    outside, total, depths = 0, 0, []
    for s in result.manifest["shards"]:
        for c in read_shard(out / s["path"])[0]:
            cam = Camera.from_dict(c.camera)
            outside += int((~cam.visible(c.joints_3d_camera.astype(np.float64), margin)).sum())
            total += c.joints_3d_camera.shape[0] * c.joints_3d_camera.shape[1]
            depths.append(c.joints_3d_camera[:, 0, 2])  # h36m17 root: pelvis
    depths = np.concatenate(depths)
    assert total > 0 and outside == 0
    assert depth_range[0] <= depths.min() and depths.max() <= depth_range[1]


def test_file_uri_output_and_upload(reference, workspace, tmp_path):
    from pyarrow import fs

    from mocap_pipeline.storage import upload

    uri = (tmp_path / "uri").as_uri()
    cfg = load_config(workspace / "parquet.yaml", output=uri)
    run(cfg, progress=False)
    assert tree_digest(tmp_path / "uri") == tree_digest(reference[0])
    # the remote path: every file copied under a temporary name, then moved
    names = [p.relative_to(reference[0]).as_posix() for p in sorted(reference[0].rglob("*"))
             if p.is_file()]
    upload(reference[0], fs.LocalFileSystem(), str(tmp_path / "remote"), names)
    assert tree_digest(tmp_path / "remote") == tree_digest(reference[0])
    assert not list((tmp_path / "remote").rglob(".*.uploading"))


def test_keep_world_stores_placed_world_joints(workspace, tmp_path):
    cfg = load_config(workspace / "hdf5.yaml", output=str(tmp_path / "w"))
    cfg.keep_world = True
    result = run(cfg, progress=False)
    clips, _ = read_shard(Path(cfg.output) / result.manifest["shards"][0]["path"])
    for c in clips:
        R, t = np.array(c.camera["R"]), np.array(c.camera["t"])
        np.testing.assert_allclose(c.joints_3d_world.astype(np.float64) @ R.T + t,
                                   c.joints_3d_camera, atol=1e-4)
        assert np.abs(c.joints_3d_world[..., 2].min()) < 0.3  # feet near the floor


@pytest.mark.parametrize("old,new", [("rig: h36m", "rig: nope.yaml"),
                                     ("regressor: h36m17", "regressor: h37m17"),
                                     ("joint_set: h36m17", "joint_set: h36m18")])
def test_run_time_config_errors_exit_2(workspace, tmp_path, capsys, old, new):
    """Settings every input would fail on are config errors (exit 2), not per-file skips."""
    bad = workspace / f"bad-{new.split(':')[0]}.yaml"
    bad.write_text((workspace / "parquet.yaml").read_text().replace(old, new))
    assert main(["run", str(bad), "--output", str(tmp_path / "o")]) == 2
    assert new.split(": ")[1] in capsys.readouterr().err
    assert not (tmp_path / "o" / "manifest.json").exists()


def test_user_regressor_is_resolved_from_the_yaml_and_its_edits_invalidate_resume(
        workspace, tmp_path):
    from mocap_pipeline.body import load_body_model
    from mocap_pipeline.regressors import load_regressor

    model = load_body_model(workspace / "models" / "smplh" / "male" / "model.npz")
    reg = load_regressor("h36m17", model).vertex_weights
    (tmp_path / "regs").mkdir()
    np.save(tmp_path / "regs" / "mine.npy", reg)
    (tmp_path / "regs" / "mine.yaml").write_text("joint_set: h36m17\n")
    cfg_path = tmp_path / "cfg.yaml"
    cfg_path.write_text((workspace / "parquet.yaml").read_text()
                        .replace("regressor: h36m17", "regressor: regs/mine.npy")
                        .replace("input: amass", f"input: {workspace / 'amass'}")
                        .replace("body_models: models", f"body_models: {workspace / 'models'}"))
    cfg = load_config(cfg_path)
    assert cfg.regressor == str(tmp_path / "regs" / "mine.npy")
    first = run(cfg, progress=False)
    assert run(cfg, progress=False).resumed_tasks == len(first.manifest["shards"])
    np.save(tmp_path / "regs" / "mine.npy", reg[[0, 4, 5, 6, 1, 2, 3] + list(range(7, 17))])
    (tmp_path / "regs" / "mine.yaml").write_text(
        "joint_set: h36m17\nrow_order: [0, 4, 5, 6, 1, 2, 3, 7, 8, 9, 10, 11, 12, 13, 14, 15, "
        "16]\n")
    again = run(cfg, progress=False)
    assert again.resumed_tasks == 0  # edited files: every task redone
    assert again.manifest["totals"]["inputs_ok"] == first.manifest["totals"]["inputs_ok"]


def test_report_statistics_and_plot(reference, tmp_path, capsys):
    from mocap_pipeline.report import corpus_statistics

    stats = json.loads(json.dumps(corpus_statistics(reference[0])))  # JSON-friendly
    m = reference[1].manifest
    assert stats["clips"] == m["totals"]["clips"] and stats["frames"] == m["totals"]["frames"]
    assert sum(stats["frames_per_camera"].values()) == stats["frames"]
    assert sum(stats["yaw_histogram"]) == stats["clips"]
    assert 0.0 <= stats["root_u"]["p0"] and stats["root_u"]["p100"] <= 1.0
    assert 0.5 < stats["root_depth_m"]["p0"] <= stats["root_depth_m"]["p100"] < 12.0
    pytest.importorskip("matplotlib")
    assert main(["report", str(reference[0]), "--plot", str(tmp_path / "r.png")]) == 0
    assert (tmp_path / "r.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
