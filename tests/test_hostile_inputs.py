"""Hostile and broken inputs: config values out of range, two runs on one folder."""

from __future__ import annotations

import fcntl
import io
import json
import os
import re
import shutil
import subprocess
import sys
import time
import zipfile

import numpy as np
import pytest

from mocap_pipeline.cli import main
from mocap_pipeline.config import load_config
from mocap_pipeline.errors import ConfigError
from mocap_pipeline.runner import run
from mocap_pipeline.shards import IN_PROGRESS, validate_corpus
from mocap_pipeline.storage import LOCK_FILE


def config_with(workspace, tmp_path, old: str, new: str):
    text = (workspace / "parquet.yaml").read_text()
    assert old in text or old == ""
    path = tmp_path / "bad.yaml"
    path.write_text((text.replace(old, new) if old else text + new)
                    .replace("input: amass", f"input: {workspace / 'amass'}")
                    .replace("body_models: models", f"body_models: {workspace / 'models'}"))
    return path


@pytest.mark.parametrize("old, new, key", [
    ("fps: 50.0", "fps: .inf", "fps"),
    ("fps: 50.0", "fps: .nan", "fps"),
    ("fps: 50.0", "fps: -50.0", "fps"),
    ("", "fps_overrides: {CMU: .nan}\n", "fps_overrides.CMU"),
    ("", "placement: {margin_px: .nan}\n", "placement.margin_px"),
    ("", "placement: {near_m: -0.5}\n", "placement.near_m"),
    ("", "placement: {min_clip_frames: -1}\n", "placement.min_clip_frames"),
    ("", "placement: {root_slack_m: .inf}\n", "placement.root_slack_m"),
    ("views_per_sequence: 2", "views_per_sequence: 100000", "views_per_sequence"),
    ("shard_frames: 1500", "shard_frames: 0", "shard_frames"),
    ("seed: 7", "seed: -1", "seed"),
    ("", "max_skipped_fraction: 1.5\n", "max_skipped_fraction"),
])
def test_numeric_settings_must_be_finite_and_in_range(workspace, tmp_path, capsys, old, new,
                                                      key):
    path = config_with(workspace, tmp_path, old, new)
    with pytest.raises(ConfigError, match=rf"key '{key}' = .* must be a finite number in"):
        load_config(path)
    assert main(["run", str(path), "--output", str(tmp_path / "out"), "--no-progress"]) == 2
    assert f"key '{key}'" in capsys.readouterr().err


def test_output_inside_the_input_is_refused(workspace, tmp_path):
    archive = workspace / "amass"
    for out in (archive, archive / "CMU" / "corpus"):
        with pytest.raises(ConfigError, match="is the input archive or inside it"):
            load_config(workspace / "parquet.yaml", output=str(out))


def test_a_second_run_on_a_locked_folder_exits_2_naming_the_holder(workspace, tmp_path,
                                                                   capsys):
    out = tmp_path / "out"
    out.mkdir()
    with open(out / LOCK_FILE, "w") as held:
        fcntl.flock(held, fcntl.LOCK_EX | fcntl.LOCK_NB)
        held.write("4242\n")
        held.flush()
        code = main(["run", str(workspace / "parquet.yaml"), "--output", str(out),
                     "--no-progress"])
    assert code == 2
    assert "another run (pid 4242) is writing here" in capsys.readouterr().err
    assert sorted(os.listdir(out)) == [LOCK_FILE]  # nothing of the refused run


def test_two_concurrent_runs_the_second_refused_the_first_valid(workspace, tmp_path):
    out = tmp_path / "out"
    first = subprocess.Popen([sys.executable, "-m", "mocap_pipeline.cli", "run",
                              str(workspace / "parquet.yaml"), "--output", str(out),
                              "--no-progress"], stdout=subprocess.PIPE,
                             stderr=subprocess.STDOUT)
    deadline = time.time() + 120
    while time.time() < deadline and not (out / IN_PROGRESS).exists():
        time.sleep(0.02)
    assert (out / IN_PROGRESS).exists(), "the first run never started"
    with pytest.raises(ConfigError, match=rf"another run \(pid {first.pid}\)"):
        run(load_config(workspace / "parquet.yaml", output=str(out)), progress=False)
    output, _ = first.communicate(timeout=300)
    assert first.returncode == 0, output.decode()
    assert validate_corpus(out) == []


# ----------------------------------------------------------------- archive entries


def _hostile_archive(workspace, root):
    """The demo's CMU subset plus one entry of every awkward kind."""
    import socket

    shutil.copytree(workspace / "amass" / "CMU", root / "CMU")
    d = root / "CMU" / "01"
    good = (d / "01_01_poses.npz").read_bytes()
    (d / "dangling.npz").symlink_to("nowhere.npz")
    (d / "loop_a.npz").symlink_to("loop_b.npz")
    (d / "loop_b.npz").symlink_to("loop_a.npz")
    os.mkfifo(d / "fifo.npz")
    (d / "zero.npz").symlink_to("/dev/zero")
    (d / "passwd.npz").symlink_to("/etc/passwd")
    (d / "inside_poses.npz").symlink_to("01_01_poses.npz")  # a link inside the root: read
    (d / "a_folder.npz").mkdir()  # a folder is walked (empty here), not an input
    with socket.socket(socket.AF_UNIX) as sock:
        sock.bind(str(d / "sock.npz"))
    (root / "CMU" / os.fsdecode(b"latin1_\xe9_poses.npz")).write_bytes(good)
    outside = root.parent / "elsewhere"
    outside.mkdir()
    (outside / "x_poses.npz").write_bytes(good)
    (root / "CMU" / "linked").symlink_to(outside, target_is_directory=True)
    return {
        "CMU/01/dangling.npz": "dangling symlink",
        "CMU/01/loop_a.npz": "symlink loop",
        "CMU/01/loop_b.npz": "symlink loop",
        "CMU/01/fifo.npz": "not a regular file (a FIFO)",
        "CMU/01/zero.npz": "symlink leads outside the archive root (to /dev/zero)",
        "CMU/01/passwd.npz": "symlink leads outside the archive root (to /etc/passwd)",
        "CMU/01/sock.npz": "not a regular file (a socket)",
        "CMU/latin1_\\xe9_poses.npz": "file name is not valid UTF-8",
        "CMU/linked/": "symlinked folder leads outside the archive root",
        "CMU/01/inside_poses.npz": None,
    }


def test_every_archive_entry_ends_ok_or_skipped_with_its_reason(workspace, tmp_path):
    archive = tmp_path / "archive"
    expected = _hostile_archive(workspace, archive)
    cfg = load_config(workspace / "parquet.yaml", input=str(archive),
                      output=str(tmp_path / "out"))
    inputs = {i["relpath"]: i for i in run(cfg, progress=False).manifest["inputs"]}
    for rel, reason in expected.items():
        if reason is None:
            assert inputs[rel]["status"] == "ok", rel
        else:
            assert inputs[rel]["status"] == "skipped" and reason in inputs[rel]["reason"], rel
    assert inputs["CMU/01/01_01_poses.npz"]["status"] == "ok"
    assert "CMU/01/a_folder.npz" not in inputs
    assert validate_corpus(tmp_path / "out") == []
    # allowed outside links are read: /etc/passwd is then a bad file, the folder's file ok
    cfg = load_config(workspace / "parquet.yaml", input=str(archive),
                      output=str(tmp_path / "out2"))
    cfg.follow_symlinks_outside = True
    inputs = {i["relpath"]: i for i in run(cfg, progress=False).manifest["inputs"]}
    assert "not a readable .npz" in inputs["CMU/01/passwd.npz"]["reason"]
    assert "a character device" in inputs["CMU/01/zero.npz"]["reason"]
    assert inputs["CMU/linked/x_poses.npz"]["status"] == "ok"


# ----------------------------------------------------------------- sizes and garbage


def _motion_arrays(**changes) -> dict:
    rng = np.random.default_rng(0)
    arrays = {"poses": rng.normal(0, 0.2, (40, 156)), "trans": np.zeros((40, 3)) + [0, 0, 0.9],
              "betas": np.zeros(16), "gender": np.array("male"),
              "mocap_framerate": np.array(60.0)}
    arrays.update(changes)
    return arrays


def _declared_frames_npz(path, frames: int) -> None:
    """An npz whose 'poses' header declares `frames` frames but holds almost no data."""
    header = io.BytesIO()
    np.lib.format.write_array_header_1_0(header, {"descr": "<f8", "fortran_order": False,
                                                  "shape": (frames, 156)})
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr("poses.npy", header.getvalue() + b"\0" * 64)
        for key, value in _motion_arrays().items():
            if key != "poses":
                member = io.BytesIO()
                np.lib.format.write_array(member, value)
                zf.writestr(f"{key}.npy", member.getvalue())


@pytest.mark.parametrize("name, make, reason", [
    ("bomb", lambda p: np.savez_compressed(p, **_motion_arrays(
        dmpls=np.zeros((40 * 1000, 8 * 50)))), "MiB decompressed, more than 1 MiB"),
    ("declared", lambda p: _declared_frames_npz(p, 10**9),
     "declares 1,000,000,000 frames, more than max_frames = 100,000"),
    ("int8", lambda p: np.savez(p, **_motion_arrays(poses=np.zeros((40, 156), np.int8))),
     "is not real floats (dtype int8)"),
    ("complex", lambda p: np.savez(p, **_motion_arrays(poses=np.zeros((40, 156), complex))),
     "is not real floats (dtype complex128)"),
    ("far", lambda p: np.savez(p, **_motion_arrays(trans=np.full((40, 3), 1e15))),
     "reaches 1e+15 m from the origin, beyond max_translation_m = 1000 m"),
])
def test_oversized_and_garbage_inputs_are_skipped_before_reading(workspace, tmp_path, name,
                                                                 make, reason):
    archive = tmp_path / "archive" / "CMU" / "01"
    archive.mkdir(parents=True)
    make(archive / f"{name}_poses.npz")
    cfg = config_with(workspace, tmp_path, "seed: 7", "seed: 7\nmax_frames: 100000\n"
                      "max_array_mb: 1\n")
    cfg = load_config(cfg, input=str(tmp_path / "archive"), output=str(tmp_path / "out"))
    (record,) = run(cfg, progress=False).manifest["inputs"]
    assert record["status"] == "skipped" and reason in record["reason"], record["reason"]


def test_negative_skinning_weights_are_refused(model_file, tmp_path):
    from mocap_pipeline.body import load_body_model
    from mocap_pipeline.errors import BodyModelError

    with np.load(model_file("smpl", "male")) as data:
        arrays = {k: data[k] for k in data.files}
    arrays["weights"][10, 3] = -0.2
    np.savez(tmp_path / "SMPL_MALE.npz", **arrays)
    with pytest.raises(BodyModelError, match="negative skinning weight.*vertex 10 joint 3"):
        load_body_model(tmp_path / "SMPL_MALE.npz")


@pytest.mark.parametrize("text, message", [
    ("a: &big [1, 2]\nb: *big\n", "YAML aliases (*big) are not accepted"),
    ("fps: 50.0\nfps: 60.0\n", "duplicate key 'fps'"),
])
def test_yaml_aliases_and_duplicate_keys_are_refused(tmp_path, text, message):
    path = tmp_path / "c.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=re.escape(message)):
        load_config(path)


# ----------------------------------------------------------------- manifest edits


def _edit_first(key, value):
    def edit(m):
        m[key][0] = value(m[key][0])
    return edit


def _drop_ok_input(m):
    m["inputs"].remove(next(i for i in m["inputs"] if i["status"] == "ok"))


def _skipped_as_ok(m):
    i = next(i for i in m["inputs"] if i["status"] == "skipped")
    i["status"], i["reason"] = "ok", None
    m["totals"]["inputs_ok"] += 1
    m["totals"]["inputs_skipped"] -= 1


@pytest.mark.parametrize("name, edit, check", [
    ("dropped ok input", _drop_ok_input, "does not list as an ok input"),
    ("skipped marked ok", _skipped_as_ok, "an ok input has clips and no reason"),
    ("totals", lambda m: m["totals"].update(frames=m["totals"]["frames"] + 1), "totals.frames"),
    ("per_split", lambda m: m["totals"]["per_split"]["train"].update(clips=1),
     "totals.per_split"),
    ("fps", lambda m: m["config"].update(fps=25.0), "the manifest's config says 25.0 Hz"),
    ("schema_version", lambda m: m.update(schema_version="9.9"), "schema_version"),
    ("root", lambda m: m["joint_set"].update(root=7), "joint_set"),
    ("flips", lambda m: m["joint_set"].update(flip_left=m["joint_set"]["flip_right"],
                                              flip_right=m["joint_set"]["flip_left"]),
     "key 'flip_left' differs from the shipped joint set h36m17"),
    ("parents", lambda m: m["joint_set"]["parents"].__setitem__(3, 1),
     "key 'parents' differs from the shipped joint set h36m17"),
])
def test_manifest_edits_are_caught(parquet_corpus, tmp_path, name, edit, check):
    out = tmp_path / "c"
    shutil.copytree(parquet_corpus[0], out)
    m = json.loads((out / "manifest.json").read_text())
    edit(m)
    (out / "manifest.json").write_text(json.dumps(m))
    problems = validate_corpus(out)
    assert any(check in p for p in problems), (name, problems)


def test_edited_input_hashes_are_caught_against_the_archive(parquet_corpus, workspace, tmp_path,
                                                            capsys):
    out = tmp_path / "c"
    shutil.copytree(parquet_corpus[0], out)
    assert main(["validate", str(out), "--inputs", str(workspace / "amass")]) == 0
    m = json.loads((out / "manifest.json").read_text())
    first = next(i for i in m["inputs"] if i["status"] == "ok")
    first["sha256"] = "0" * 64
    (out / "manifest.json").write_text(json.dumps(m))
    assert validate_corpus(out) == []  # without the archive the edit cannot be seen
    assert main(["validate", str(out), "--inputs", str(workspace / "amass")]) == 1
    assert f"{first['relpath']!r} differs from" in capsys.readouterr().out


def test_a_negative_margin_in_the_manifest_does_not_loosen_the_check(parquet_corpus,
                                                                     tmp_path, monkeypatch):
    import mocap_pipeline.shards.manifest as manifest_mod

    out = tmp_path / "c"
    shutil.copytree(parquet_corpus[0], out)
    m = json.loads((out / "manifest.json").read_text())
    m["config"]["placement"]["margin_px"] = -1e9
    (out / "manifest.json").write_text(json.dumps(m))
    seen = []
    real = manifest_mod.validate_shard

    def spy(path, margin_px=0.0, **kwargs):
        seen.append(margin_px)
        return real(path, margin_px=margin_px, **kwargs)

    monkeypatch.setattr(manifest_mod, "validate_shard", spy)
    validate_corpus(out)
    assert seen and set(seen) == {0.0}


def test_cleanup_touches_only_this_tools_files_and_other_corpora_need_overwrite(
        parquet_corpus, workspace, tmp_path, capsys):
    out = tmp_path / "c"
    shutil.copytree(parquet_corpus[0], out)
    (out / "shard-notes.txt").write_text("mine")
    (out / "shard-dir").mkdir()
    (out / ".notes.tmp-keep").write_text("mine too")
    (out / "shard-99999.parquet").write_bytes(b"an old plan's shard")
    cfg = load_config(workspace / "parquet.yaml", output=str(out))
    run(cfg, progress=False)  # same config: resumes, cleans only its own names
    assert (out / "shard-notes.txt").read_text() == "mine" and (out / "shard-dir").is_dir()
    assert (out / ".notes.tmp-keep").exists() and not (out / "shard-99999.parquet").exists()
    hdf5 = workspace / "hdf5.yaml"
    assert main(["run", str(hdf5), "--output", str(out), "--no-progress"]) == 2
    assert "holds a corpus made from another config" in capsys.readouterr().err
    assert validate_corpus(out) == []  # the old corpus is intact
    assert main(["run", str(hdf5), "--output", str(out), "--no-progress", "--overwrite"]) == 0
    assert json.loads((out / "manifest.json").read_text())["config"]["format"] == "hdf5"


@pytest.mark.parametrize("command", ["inspect", "report"])
@pytest.mark.parametrize("damage", ['{"totals": 3}', "not json", '{"inputs": []}'])
def test_damaged_manifests_give_a_message_not_a_traceback(parquet_corpus, tmp_path, capsys,
                                                          command, damage):
    out = tmp_path / "c"
    shutil.copytree(parquet_corpus[0], out)
    (out / "manifest.json").write_text(damage)
    assert main([command, str(out)]) == 2
    err = capsys.readouterr().err
    assert f"{out / 'manifest.json'} is damaged" in err and "mocap-pipeline validate" in err
