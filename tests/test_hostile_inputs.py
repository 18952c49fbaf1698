"""Hostile and broken inputs: config values out of range, two runs on one folder."""

from __future__ import annotations

import fcntl
import io
import json
import os
import pickle
import re
import shutil
import struct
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


@pytest.mark.slow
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


# ----------------------------------------------------------------- one run, every bad entry
# Points 1, 2 and 8 of the issue: every kind of archive entry, the memory cases (with small
# configured limits) and the garbage cases sit in one archive, converted by one run.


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


def _symlink(target, directory=False):
    return lambda path, root: path.symlink_to(target, target_is_directory=directory)


def _loop(path, root):
    path.symlink_to(path.with_name("loop_b.npz"))
    path.with_name("loop_b.npz").symlink_to(path)


def _socket(path, root):
    import socket

    with socket.socket(socket.AF_UNIX) as sock:
        sock.bind(str(path))


def _outside_folder(path, root):
    outside = root.parent / "elsewhere"
    outside.mkdir()
    shutil.copy(root / "CMU" / "01" / "01_01_poses.npz", outside / "x_poses.npz")
    path.symlink_to(outside, target_is_directory=True)


def _latin1_name(path, root):
    shutil.copy(root / "CMU" / "01" / "01_01_poses.npz",
                path.parent / os.fsdecode(b"latin1_\xe9_poses.npz"))


def _npz(**changes):
    return lambda path, root: np.savez(path, **_motion_arrays(**changes))


#: (entry, how to make it, the manifest's reason: None for an ok input). Paths are under
#: the archive root; the demo's CMU subset is there too (its files stay ok).
ENTRIES = [
    ("CMU/01/dangling.npz", _symlink("nowhere.npz"), "dangling symlink"),
    ("CMU/01/loop_a.npz", _loop, "symlink loop"),
    ("CMU/01/loop_b.npz", None, "symlink loop"),  # made with loop_a
    ("CMU/01/fifo.npz", lambda path, root: os.mkfifo(path), "not a regular file (a FIFO)"),
    ("CMU/01/sock.npz", _socket, "not a regular file (a socket)"),
    ("CMU/01/zero.npz", _symlink("/dev/zero"),
     "symlink leads outside the archive root (to /dev/zero)"),
    ("CMU/01/passwd.npz", _symlink("/etc/passwd"),
     "symlink leads outside the archive root (to /etc/passwd)"),
    ("CMU/linked/", _outside_folder, "symlinked folder leads outside the archive root"),
    ("CMU/latin1_\\xe9_poses.npz", _latin1_name, "file name is not valid UTF-8"),
    ("CMU/01/inside_poses.npz", _symlink("01_01_poses.npz"), None),  # inside the root: read
    ("CMU/01/bomb_poses.npz", lambda path, root: np.savez_compressed(
        path, **_motion_arrays(dmpls=np.zeros((40 * 1000, 8 * 50)))),
     "MiB decompressed, more than 8 MiB"),
    ("CMU/01/declared7_poses.npz", lambda path, root: _declared_frames_npz(path, 10**7),
     "declares 10,000,000 frames, more than max_frames = 100,000"),
    ("CMU/01/declared9_poses.npz", lambda path, root: _declared_frames_npz(path, 10**9),
     "declares 1,000,000,000 frames, more than max_frames = 100,000"),
    ("CMU/01/int8_poses.npz", _npz(poses=np.zeros((40, 156), np.int8)),
     "is not real floats (dtype int8)"),
    ("CMU/01/complex_poses.npz", _npz(poses=np.zeros((40, 156), complex)),
     "is not real floats (dtype complex128)"),
    ("CMU/01/far_poses.npz", _npz(trans=np.full((40, 3), 1e15)),
     "reaches 1e+15 m from the origin, beyond max_translation_m = 1000 m"),
]

HOSTILE_LIMITS = "max_frames: 100000\nmax_array_mb: 8\nmax_skipped_fraction: 1.0\n"


def _config_file(workspace, folder, extra: str):
    text = ((workspace / "parquet.yaml").read_text()
            .replace("input: amass", f"input: {workspace / 'amass'}")
            .replace("body_models: models", f"body_models: {workspace / 'models'}"))
    path = folder / "hostile.yaml"
    path.write_text(text + extra)
    return path


@pytest.fixture(scope="module")
def hostile_run(workspace, tmp_path_factory):
    """(exit code, manifest inputs by relpath, output folder) of one CLI run over an archive
    holding every entry of ENTRIES beside the demo's CMU subset."""
    base = tmp_path_factory.mktemp("hostile")
    root = base / "archive"
    shutil.copytree(workspace / "amass" / "CMU", root / "CMU")
    (root / "CMU" / "01" / "a_folder.npz").mkdir()  # a folder is walked, not an input
    for rel, make, _ in ENTRIES:
        if make is not None:
            make(root / rel.rstrip("/"), root)
    config = _config_file(workspace, base, HOSTILE_LIMITS)
    code = main(["run", str(config), "--input", str(root), "--output", str(base / "out"),
                 "--no-progress"])
    manifest = json.loads((base / "out" / "manifest.json").read_text())
    return code, {i["relpath"]: i for i in manifest["inputs"]}, base


@pytest.mark.parametrize("rel, make, reason", ENTRIES, ids=[e[0] for e in ENTRIES])
def test_every_bad_entry_is_accounted_for_with_its_reason(hostile_run, rel, make, reason):
    _, inputs, _ = hostile_run
    if reason is None:
        assert inputs[rel]["status"] == "ok", inputs[rel]
    else:
        assert inputs[rel]["status"] == "skipped" and reason in inputs[rel]["reason"], \
            inputs[rel]


def test_the_run_over_every_bad_entry_finishes_and_accounts_for_each(hostile_run, workspace):
    code, inputs, base = hostile_run
    assert code == 0
    good = {f"CMU/{p.relative_to(workspace / 'amass' / 'CMU').as_posix()}"
            for p in (workspace / "amass" / "CMU").rglob("*.npz")}
    assert set(inputs) == good | {rel for rel, _, _ in ENTRIES}  # each one, nothing else
    assert inputs["CMU/01/01_01_poses.npz"]["status"] == "ok"
    assert validate_corpus(base / "out") == []


def test_outside_links_are_read_when_the_config_allows(hostile_run, workspace):
    _, _, base = hostile_run
    cfg = load_config(_config_file(workspace, base, HOSTILE_LIMITS), input=str(base / "archive"),
                      output=str(base / "out2"))
    cfg.follow_symlinks_outside = True
    inputs = {i["relpath"]: i for i in run(cfg, progress=False).manifest["inputs"]}
    assert "not a readable .npz" in inputs["CMU/01/passwd.npz"]["reason"]
    assert "a character device" in inputs["CMU/01/zero.npz"]["reason"]
    assert inputs["CMU/linked/x_poses.npz"]["status"] == "ok"


# ----------------------------------------------------------------- body-model files


P2 = b"\x80\x02"  # protocol 2, as the official SMPL pickles


def _global(module: str, name: str) -> bytes:
    return b"c" + f"{module}\n{name}\n".encode()


def _name(text: str) -> bytes:  # SHORT_BINSTRING: a Python 2 str, read as latin-1
    return b"U" + bytes([len(text)]) + text.encode()


def _model_dict(key: str, value_ops: bytes) -> bytes:
    """A pickled {key: value}; `value_ops` are the opcodes that push the value."""
    return P2 + b"}(" + _name(key) + value_ops + b"u."


def _stand_in(module: str, name: str, state: dict) -> bytes:
    """Opcodes pushing copy_reg._reconstructor(module.name, object, None) with `state`."""
    return (_global("copy_reg", "_reconstructor") + b"(" + _global(module, name)
            + _global("__builtin__", "object") + b"NtR" + pickle.dumps(state, protocol=2)[2:-1]
            + b"b")


_CHUMPY_LOOP = (_global("copy_reg", "_reconstructor") + b"(" + _global("chumpy.ch", "Ch")
                + _global("__builtin__", "object") + b"NtRq\x01}(" + _name("x") + b"h\x01ub")
_HUGE = b"\x8a\x05\x00\xe8\x76\x48\x17"  # LONG1: 10**11


def _sparse(shape, data, indices, indptr) -> bytes:
    return _model_dict("J_regressor", _stand_in("scipy.sparse.csc", "csc_matrix", {
        "_shape": shape, "data": data, "indices": indices, "indptr": indptr}))


def _cut_model_pickle() -> bytes:
    data = pickle.dumps({"v_template": np.zeros((100, 3)), "weights": np.zeros((100, 24))},
                        protocol=2)
    return data[: len(data) // 2]


#: hostile body-model pickles, built opcode by opcode, and the reason each must give
PICKLES = [
    ("bytes of 2**50", b"\x80\x04\x8e" + struct.pack("<Q", 1 << 50) + b"abc",
     "declares an object too large for memory"),
    ("text of 2**40", b"\x80\x04\x8d" + struct.pack("<Q", 1 << 40) + b"abc",
     "declares an object too large for memory"),
    ("frame of 2**50", b"\x80\x04\x95" + struct.pack("<Q", 1 << 50) + b"}.",
     "declares an object too large for memory"),
    ("array of 10**11", _model_dict("v_template", _global("numpy.core.multiarray",
                                                          "_reconstruct") + b"("
                                    + _global("numpy", "ndarray") + _HUGE + b"\x85" +
                                    _name("O") + b"tR"),
     "an array declares the shape (100000000000,) (800,000,000,000 bytes), more than"),
    ("ndarray called", _model_dict("v_template", _global("numpy", "ndarray") + b"(" + _HUGE
                                   + b"\x85tR"), "calls numpy.ndarray directly"),
    ("sparse of 2**32 values", _sparse((1 << 16, 1 << 16), [], [], []),
     "larger than any model matrix"),
    ("sparse index out of range", _sparse((2, 2), [1.0], [5], [0, 1, 1]),
     "an index lies outside 0..1"),
    ("sparse offsets falling", _sparse((2, 2), [1.0], [0], [0, 1, 0]),
     "indptr is not 3 rising offsets from 0"),
    ("chumpy loop", _model_dict("v_template", _CHUMPY_LOOP), "wrapped more than 8 deep"),
    ("huge decimal", P2 + b"(" + _name("k") + b"L" + b"9" * 10**5 + b"L\nd.",
     "not a readable pickle (Exceeds the limit"),
    ("key of nested tuples", P2 + b"}()" + b"\x85" * 10**5 + b"K\x01u.", "a key of type tuple"),
    ("truncated", _cut_model_pickle(), "pickle data was truncated"),
    ("empty", b"", "the pickle is empty or cut short"),
    ("garbage", b"\x00\x01\x02hello", "invalid load key"),
    ("bad memo", P2 + b"}h\x05.", "Memo value not found at index 5"),
    ("protocol 9", b"\x80\x09}.", "unsupported pickle protocol: 9"),
    ("forbidden global", _model_dict("v_template", _global("os", "system") + b"(" +
                                     _name("true") + b"tR"), "forbidden object os.system"),
    ("not a dict", pickle.dumps([1, 2, 3], protocol=2), "expected a dict of arrays, found list"),
    ("missing keys", pickle.dumps({"v_template": np.zeros((4, 3))}, protocol=2),
     "missing array(s) shapedirs, posedirs"),
]


@pytest.mark.parametrize("name, data, reason", PICKLES, ids=[p[0] for p in PICKLES])
def test_hostile_model_pickles_give_a_one_line_reason(tmp_path, name, data, reason):
    from mocap_pipeline.body import load_body_model
    from mocap_pipeline.errors import BodyModelError

    path = tmp_path / "SMPL_MALE.pkl"
    path.write_bytes(data)
    with pytest.raises(BodyModelError) as caught:
        load_body_model(path)
    message = str(caught.value)
    assert message.startswith(f"{path}: ") and reason in message, message
    assert "\n" not in message and "MemoryError" not in message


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
    ("config", lambda m: m["config"].update(seed=m["config"]["seed"] + 1),
     "the config does not hash to config_sha256"),
    ("input field", lambda m: m["inputs"][0].update(source_fps=m["inputs"][0]["source_fps"] * 2),
     "differs from its part-manifest in source_fps"),
    ("input sha256", lambda m: m["inputs"][0].update(sha256="0" * 64),
     "differs from its part-manifest in sha256"),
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
    assert any("differs from its part-manifest in sha256" in p for p in validate_corpus(out))
    for part_path in (out / "parts").glob("*.json"):  # the same edit in its part-manifest
        part = json.loads(part_path.read_text())
        for i in part["inputs"]:
            if i["relpath"] == first["relpath"]:
                i["sha256"] = first["sha256"]
        part_path.write_text(json.dumps(part))
    assert validate_corpus(out) == []  # without the archive that edit cannot be seen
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


# ----------------------------------------------------------------- point 9: the environment


@pytest.mark.parametrize("command", ["run", "run-below", "demo", "h36m", "3dhp-test"])
def test_an_existing_file_as_output_is_a_one_line_usage_error(workspace, tmp_path, capsys,
                                                              command):
    taken = tmp_path / "taken"
    taken.write_text("someone's file")
    out = taken / "corpus" if command == "run-below" else taken
    args = {"run": ["run", str(workspace / "parquet.yaml"), "--no-progress"],
            "demo": ["demo"], "h36m": ["h36m", "--data-3d", str(tmp_path / "none.npz")],
            "3dhp-test": ["3dhp-test", "--root", str(tmp_path)]}[command.split("-below")[0]]
    assert main(args + ["--output", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert f"{taken} is an existing file, not a folder; choose another --output" in err
    assert taken.read_text() == "someone's file"


def _killed_worker(monkeypatch):
    """joblib's Parallel whose pool loses a worker to SIGKILL after the first batch (the
    real thing is in benchmarks/attack_campaign.py: a kill -9 takes seconds to set up)."""
    import joblib
    from joblib.externals.loky.process_executor import TerminatedWorkerError

    class Parallel:
        def __init__(self, **kwargs):
            pass

        def __call__(self, calls):
            fn, args, kwargs = next(iter(calls))
            yield fn(*args, **kwargs)
            raise TerminatedWorkerError(
                "A worker process managed by the executor was unexpectedly terminated. ...\n"
                "The exit codes of the workers are {SIGKILL(-9)}\n...")

    monkeypatch.setattr(joblib, "Parallel", Parallel)


def _full_disk(name_pattern: str, after: int):
    """A write that fails with ENOSPC, as pyarrow and h5py raise it, on the files named
    like `name_pattern` once `after` of them were written."""
    import errno

    import mocap_pipeline.corpus_folder as corpus_folder

    def inject(monkeypatch):
        calls = []
        for fn_name in ("write_shard", "write_json"):
            real = getattr(corpus_folder, fn_name)

            def fake(path, *args, _real=real, **kwargs):
                if re.fullmatch(name_pattern, path.name):
                    calls.append(path)
                    if len(calls) > after:
                        raise OSError(errno.ENOSPC, "Error writing bytes to file. Detail: "
                                      "[errno 28] No space left on device")
                return _real(path, *args, **kwargs)

            monkeypatch.setattr(corpus_folder, fn_name, fake)
    return inject


#: (kind, workers, how to cause it, what the one-line message must say)
ENVIRONMENT = [
    ("killed worker", 2, _killed_worker,
     r"a worker process was killed while writing .* \(exit codes \{SIGKILL\(-9\)\}"),
    ("full disk, shard", 1, _full_disk(r"shard-\d+\.parquet", 1),
     r"shard-00001\.parquet: no space left on the device of .* \(Error writing bytes"),
    ("full disk, manifest", 1, _full_disk("manifest.json", 0),
     r"manifest\.json: no space left on the device"),
]


@pytest.mark.parametrize("kind, workers, cause, message", ENVIRONMENT,
                         ids=[e[0] for e in ENVIRONMENT])
def test_a_killed_worker_or_full_disk_is_one_line_exit_1_and_a_rerun_resumes(
        workspace, tmp_path, capsys, monkeypatch, kind, workers, cause, message):
    from mocap_pipeline.files import sha256_file

    archive, out = tmp_path / "archive", tmp_path / "out"
    shutil.copytree(workspace / "amass" / "CMU", archive / "CMU")
    config = config_with(workspace, tmp_path, "shard_frames: 1500", "shard_frames: 200")
    cause(monkeypatch)  # one task per input: three tasks
    assert main(["run", str(config), "--input", str(archive), "--output", str(out),
                 "--workers", str(workers), "--no-progress"]) == 1
    err = capsys.readouterr().err
    (line,) = [line for line in err.splitlines() if line.startswith("error:")]
    assert re.search(message, line) and "rerun the same command" in line, line
    assert "Traceback" not in err and not list(out.glob(".*.tmp-*"))  # nothing half-written
    parts = [json.loads(p.read_text()) for p in sorted((out / "parts").glob("*.json"))]
    assert parts and all(sha256_file(out / p["shard"]["path"]) == p["shard"]["sha256"]
                         for p in parts if p["shard"])  # finished shards are intact
    monkeypatch.undo()
    result = run(load_config(config, input=str(archive), output=str(out)), progress=False)
    assert 0 < result.resumed_tasks == len(parts) < 3 or kind == "full disk, manifest"
    assert result.resumed_tasks == len(parts) and validate_corpus(out) == []


# ----------------------------------------------------------------- resume trusts no part


def _edit_part(path, change):
    part = json.loads(path.read_text())
    change(part)
    path.write_text(json.dumps(part))


def _other_sha(part):
    next(i for i in part["inputs"] if i["status"] == "ok")["sha256"] = "0" * 64


def test_resume_checks_each_part_against_its_inputs_and_redoes_the_task(parquet_corpus,
                                                                       workspace, tmp_path):
    out = tmp_path / "c"
    shutil.copytree(parquet_corpus[0], out)
    paths = sorted((out / "parts").glob("*.json"))  # three tasks: one edit each
    _edit_part(paths[0], _other_sha)
    _edit_part(paths[1], lambda part: part.update(config_sha256="f" * 64))
    paths[2].write_text("{not json")
    result = run(load_config(workspace / "parquet.yaml", output=str(out)), progress=False)
    for path, reason in zip(paths, ["is not what its part-manifest records (",
                                    "its part-manifest was made with another config",
                                    "its part-manifest is unreadable"], strict=True):
        assert any(w.startswith(f"{path.stem}: redone: ") and reason in w
                   for w in result.warnings), (path.stem, reason, result.warnings)
    assert result.resumed_tasks == 0
    made, original = (dict(m, config=dict(m["config"], output="")) for m in
                      (result.manifest, parquet_corpus[1].manifest))
    assert made == original  # the same corpus, to the byte
    for shard in result.manifest["shards"]:
        path = shard["path"]
        assert (out / path).read_bytes() == (parquet_corpus[0] / path).read_bytes()


#: the other disagreements, checked without a rerun: (edit of the part, or of its shard
#: file, and the reason)
PART_PROBLEMS = [
    (lambda part, out: part["inputs"][0].update(relpath="CMU/elsewhere.npz"),
     "lists other inputs than the plan gives this task"),
    (lambda part, out: part["inputs"][0].update(bytes=1), "is not what its part-manifest"),
    (lambda part, out: part["shard"].update(clips=part["shard"]["clips"] + 1),
     "its shard entry says"),
    (lambda part, out: part["shard"].update(bytes="many"), "shard entry or clip counts are "
                                                            "malformed"),
    (lambda part, out: part["shard"].update(path="../elsewhere.parquet"), "is missing"),
    (lambda part, out: part.update(shard=None), "has clips but no shard"),
    (lambda part, out: (out / part["shard"]["path"]).write_bytes(b"x" * part["shard"]["bytes"]),
     "differs from the sha256 its part-manifest records"),
    (lambda part, out: part.update(task_key="0" * 64), "the body models, regressors, rigs or "
                                                       "package version changed"),
    (lambda part, out: None, None),  # untouched: resumable
]


@pytest.mark.parametrize("edit, reason", PART_PROBLEMS)
def test_a_part_that_disagrees_with_its_inputs_or_shard_is_not_resumed(parquet_corpus,
                                                                      workspace, tmp_path,
                                                                      edit, reason):
    from mocap_pipeline.resume import Verdict, check_resume, input_entry

    out = tmp_path / "c"
    shutil.copytree(parquet_corpus[0], out)
    path = out / "parts" / "shard-00000.json"
    part = json.loads(path.read_text())
    root = workspace / "amass"
    entries = [input_entry(root, i["relpath"], False) for i in part["inputs"]]
    key, cfg_sha = part["task_key"], part["config_sha256"]
    edit(part, out)
    path.write_text(json.dumps(part))
    check = check_resume(path, key, cfg_sha, entries, out)
    if reason is None:  # reused as it is on disk
        assert check.verdict is Verdict.REUSE and check.part.to_dict() == part, check
    else:
        assert check.verdict is Verdict.REDO and reason in check.reason, check
