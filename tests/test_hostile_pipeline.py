"""Hostile pipeline runs, round 2 (issue 20, parts 6, 7 and 10): one table per surface,
each row with the one line it must give and the exit code of the run.

- ENTRIES: npz members np.load reads whatever their name (no ``.npy``), stored twice, with
  forged headers; SPLIT_OVERLAPS: one file in two splits (the run is refused).
- MID_RUN: an input deleted, appended to, rewritten or swapped for a FIFO at each step
  between the listing and its conversion (deterministic hooks on what the runner calls,
  no sleeps); the run goes on, the file is a skipped input, the others' work is kept.
- FOLDER: the output folder removed or replaced during the run, read-only, or a folder
  in the lock file's place.
- DASK: a cluster whose workers are all closed, and timeouts that are not seconds.

The runs are small: motions of 100 frames, a body-model folder of SMPL-H only, and the
regressor check of ``preflight`` made once per module (it loads every body model, and no
row is about it).
"""

from __future__ import annotations

import contextlib
import errno
import io
import json
import os
import shutil
import signal
import tracemalloc
import warnings
import zipfile
from pathlib import Path

import numpy as np
import pytest

import mocap_pipeline.resume as resume
import mocap_pipeline.runner as runner
import mocap_pipeline.sources.amass as amass
import mocap_pipeline.storage as storage
from mocap_pipeline.cli import main
from mocap_pipeline.config import load_config
from mocap_pipeline.errors import BadInput
from mocap_pipeline.files import sha256_file
from mocap_pipeline.parts import read_part
from mocap_pipeline.records import InputRecord
from mocap_pipeline.shards import IN_PROGRESS, validate_corpus
from mocap_pipeline.sources.amass import ReadLimits, read_motion
from mocap_pipeline.sources.splits import load_split_table, split_overlap

#: small limits, so the refusals are cheap to reach; one task per 100-frame input
CONFIG = """
input: {root}
body_models: {models}
output: {out}
regressor: h36m17
joint_set: h36m17
fps: 50.0
splits: amass
rig: h36m
views_per_sequence: 2
shard_frames: 150
seed: 3
max_frames: 100000
max_array_mb: 8
max_skipped_fraction: 1.0
"""
LIMITS = ReadLimits(max_frames=100_000, max_array_bytes=8 << 20)


def motion_arrays(frames: int = 100) -> dict[str, np.ndarray]:
    """A plausible SMPL-H motion at 50 Hz (the converter places every one of these, and
    validate's plausibility checks accept it): a random pose swaying smoothly, 0.1 rad
    at most per joint axis, at 0.5 Hz."""
    rng = np.random.default_rng(frames)
    sway = np.sin(2 * np.pi * 0.5 * np.arange(frames) / 50.0)[:, None]
    return {"poses": rng.normal(0, 0.2, 156) + 0.1 * sway * rng.uniform(-1, 1, 156),
            "trans": np.zeros((frames, 3)) + [0, 0, 0.9], "betas": np.zeros(16),
            "gender": np.array("male"), "mocap_framerate": np.array(50.0)}


def npy(array: np.ndarray) -> bytes:
    member = io.BytesIO()
    np.lib.format.write_array(member, np.asanyarray(array))
    return member.getvalue()


def header_only(shape: tuple, descr: str = "<f8") -> bytes:
    """A .npy member declaring `shape` but holding 64 bytes of data."""
    member = io.BytesIO()
    np.lib.format.write_array_header_1_0(member, {"descr": descr, "fortran_order": False,
                                                  "shape": shape})
    return member.getvalue() + b"\0" * 64


def write_members(path: Path, rename: dict[str, str] | None = None,
                  replace: dict[str, bytes] | None = None,
                  extra: tuple[tuple[str, bytes], ...] = ()) -> None:
    """A deflated npz of ``motion_arrays()``: `rename` stores a key under another member
    name, `replace` gives a key other bytes, `extra` adds members (names may repeat)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with warnings.catch_warnings():  # a repeated member name is the point of some rows
        warnings.simplefilter("ignore", UserWarning)
        with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zf:
            for key, value in motion_arrays().items():
                data = (replace or {}).get(key, npy(value))
                zf.writestr((rename or {}).get(key, f"{key}.npy"), data)
            for name, data in extra:
                zf.writestr(name, data)


def write_motion(path: Path, **changes) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez(path, **{**motion_arrays(), **changes})
    return path


def cli(config: Path, *extra: object) -> tuple[int, str, str]:
    """(exit code, stdout, stderr) of ``mocap-pipeline run CONFIG --no-progress EXTRA``."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(["run", str(config), "--no-progress", *map(str, extra)])
    return code, out.getvalue(), err.getvalue()


def error_line(err: str) -> str:
    """The one ``error:`` line of a run's stderr (there must be exactly one)."""
    assert "Traceback" not in err, err
    (line,) = [line for line in err.splitlines() if line.startswith("error:")]
    return line


class Blocked(BaseException):
    """Raised by ``no_hang``'s alarm: no ``except Exception`` (or TimeoutError) of the code
    under test can swallow it."""


@contextlib.contextmanager
def no_hang(seconds: int = 120):
    """Fail instead of hanging when the code under test blocks (on a FIFO, forever)."""
    def stop(signum, frame):
        raise Blocked(f"blocked for {seconds} s")

    previous = signal.signal(signal.SIGALRM, stop)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)


@pytest.fixture(scope="module")
def models(model_dir, tmp_path_factory) -> Path:
    """The session's synthetic SMPL-H models and DMPLs alone (preflight loads them all)."""
    folder = tmp_path_factory.mktemp("smplh_models")
    for name in ("smplh", "dmpls"):
        (folder / name).symlink_to(model_dir / name, target_is_directory=True)
    return folder


@pytest.fixture(scope="module", autouse=True)
def preflight_once():
    """``runner.preflight`` once per config and body-model folder in this module."""
    real, made = runner.preflight, {}

    def once(cfg):
        key = (cfg.sha256(), cfg.body_models)
        if key not in made:
            made[key] = real(cfg)
        return made[key]

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(runner, "preflight", once)
        yield


def config_file(folder: Path, root: Path, models: Path, out: Path) -> Path:
    path = folder / f"{out.name}.yaml"
    path.write_text(CONFIG.format(root=root, models=models, out=out))
    return path


# ----------------------------------------------------------------- archive entries

KEYS = tuple(motion_arrays())
#: (entry, how write_members makes it, the manifest's reason; None: converted)
ENTRIES = [
    ("CMU/10/bomb_noext_poses.npz",
     dict(rename={"poses": "poses"}, replace={"poses": npy(np.zeros((10_000, 156)))}),
     "array 'poses' is 12 MiB decompressed, more than 8 MiB (max_array_mb)"),
    ("CMU/10/frames_noext_poses.npz",
     dict(rename={"trans": "trans"}, replace={"trans": header_only((10**7, 3))}),
     "key 'trans' declares 10,000,000 frames, more than max_frames = 100,000"),
    ("CMU/10/forged_noext_poses.npz",
     dict(rename={"poses": "poses"}, replace={"poses": header_only((90_000, 156))}),
     "key 'poses' declares 112,320,000 bytes of data (shape (90000, 156)) but its member "
     "holds 192 bytes"),
    ("CMU/10/twice_poses.npz", dict(extra=(("poses", npy(np.zeros((100, 156)))),)),
     "key 'poses' is stored twice (members 'poses.npy' and 'poses')"),
    ("CMU/10/same_name_twice_poses.npz", dict(extra=(("poses.npy", npy(np.zeros((9, 156)))),)),
     "key 'poses' is stored twice (members 'poses.npy' and 'poses.npy')"),
    ("CMU/10/int_noext_poses.npz",
     dict(rename={"betas": "betas"}, replace={"betas": npy(np.zeros(16, np.int8))}),
     "key 'betas' is not real floats (dtype int8)"),
    ("CMU/10/raw_gender_poses.npz", dict(rename={"gender": "gender"}, replace={"gender": b"male"}),
     "unreadable .npz directory or array header (EOF: reading magic string"),
    ("CMU/10/fps_values_poses.npz", dict(replace={"mocap_framerate": header_only((10**9,))}),
     "key 'mocap_framerate' declares 8,000,000,000 bytes of data"),
    ("CMU/10/noext_good_poses.npz", dict(rename={k: k for k in KEYS}), None),
]


# ----------------------------------------------------------------- inputs changing mid-run


def _delete(path: Path) -> None:
    path.unlink()


def _append(path: Path) -> None:
    with open(path, "ab") as stream:
        stream.write(b"\0" * 100)


def _rewrite(path: Path) -> None:  # the same size, one byte of the poses other
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))


def _fifo(path: Path) -> None:
    path.unlink()
    os.mkfifo(path)


#: (entry, when it changes, how, the manifest's reason). When: "planned" between the
#: planner's look at the file and its header read; "before entry" after the listing,
#: before its task looks at it; "after stat" between that look and its hash; "after
#: entry" after its task hashed it, before conversion; "while read" during the read.
MID_RUN = [
    ("CMU/20/deleted_poses.npz", "after entry", _delete,
     "file vanished during the run (deleted or moved after it was listed)"),
    ("CMU/20/appended_poses.npz", "after entry", _append, "file changed during the run (sha256 "),
    ("CMU/20/rewritten_poses.npz", "after entry", _rewrite,
     "file changed during the run (sha256 "),
    ("CMU/20/fifo_poses.npz", "after entry", _fifo,
     "file changed during the run: now not a regular file (a FIFO)"),
    ("CMU/20/written_poses.npz", "while read", _append,
     "file changed during the run (written to while being read"),
    ("CMU/20/gone_poses.npz", "before entry", _delete,
     "file vanished while the archive was listed"),
    ("CMU/20/fifo_hash_poses.npz", "after stat", _fifo,
     "not a regular file (a FIFO); only regular .npz files are read"),
    ("CMU/20/fifo_plan_poses.npz", "planned", _fifo,
     "not a regular file (a FIFO); only regular .npz files are read"),
]


def _install_changes(patch: pytest.MonkeyPatch, root: Path) -> None:
    """Wrap what the runner calls at each step of MID_RUN's "when" so that each row's
    change happens there, once, to its file."""
    pending = {(when, rel): change for rel, when, change, _ in MID_RUN}

    def fire(when: str, rel: str) -> None:
        change = pending.pop((when, rel), None)
        if change is not None:
            change(root / rel)

    def relative(path) -> str:
        return Path(path).relative_to(root).as_posix()

    header_frames, input_entry = runner.header_frames, runner.input_entry
    check_resume, entry_problem = runner.check_resume, resume.entry_problem
    check_headers = amass._check_headers

    def planned(path):
        fire("planned", relative(path))
        return header_frames(path)

    def before_entry(root_, rel, follow):
        fire("before entry", rel)
        return input_entry(root_, rel, follow)

    def after_stat(root_, rel, follow):
        problem = entry_problem(root_, rel, follow)
        fire("after stat", rel)
        return problem

    def after_entry(part_path, key, cfg_sha, entries, out):
        for e in entries:
            fire("after entry", e.relpath)
        return check_resume(part_path, key, cfg_sha, entries, out)

    def while_read(stream, relpath, limits):
        fire("while read", relpath)
        return check_headers(stream, relpath, limits)

    patch.setattr(runner, "header_frames", planned)
    patch.setattr(runner, "input_entry", before_entry)
    patch.setattr(resume, "entry_problem", after_stat)
    patch.setattr(runner, "check_resume", after_entry)
    patch.setattr(amass, "_check_headers", while_read)


@pytest.fixture(scope="module")
def hostile_run(models, tmp_path_factory):
    """One CLI run over an archive holding a good input, every ENTRIES file and every
    MID_RUN file (copies of the good one, in its split), MID_RUN's changes made as the run
    reaches each step: (exit code, stdout, stderr, manifest inputs by path, folders)."""
    base = tmp_path_factory.mktemp("hostile_pipeline")
    root, out = base / "archive", base / "out"
    good = write_motion(root / "CMU" / "01" / "good_poses.npz")
    for rel, how, _ in ENTRIES:
        write_members(root / rel, **how)
    for rel, *_ in MID_RUN:
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(good, root / rel)
    config = config_file(base, root, models, out)
    with pytest.MonkeyPatch.context() as patch, no_hang():
        _install_changes(patch, root)
        code, stdout, stderr = cli(config)
    manifest = json.loads((out / "manifest.json").read_text())
    return code, stdout, stderr, {i["relpath"]: i for i in manifest["inputs"]}, base


def _reason_line(stdout: str, reason: str) -> str:
    """The summary's one line for `reason` (``  skipped 1 x <reason>``)."""
    lines = [line for line in stdout.splitlines()
             if line.startswith("  skipped ") and reason in line]
    assert len(lines) == 1, (reason, stdout)
    return lines[0]


@pytest.mark.parametrize("rel, how, reason", ENTRIES, ids=[e[0] for e in ENTRIES])
def test_every_member_np_load_would_read_passes_the_limits(hostile_run, rel, how, reason):
    code, stdout, _, inputs, _ = hostile_run
    assert code == 0  # the run goes on; the file is accounted for
    if reason is None:
        assert inputs[rel]["status"] == "ok" and inputs[rel]["clips"] > 0, inputs[rel]
    else:
        assert inputs[rel]["status"] == "skipped" and reason in inputs[rel]["reason"], \
            inputs[rel]
        assert _reason_line(stdout, reason).startswith("  skipped 1 x ")


@pytest.mark.parametrize("rel, when, change, reason", MID_RUN, ids=[r[0] for r in MID_RUN])
def test_an_input_changed_mid_run_is_a_skipped_input_and_its_task_is_redone(
        hostile_run, rel, when, change, reason):
    code, stdout, _, inputs, base = hostile_run
    assert code == 0
    record = inputs[rel]
    assert record["status"] == "skipped" and record["reason"].startswith(reason), record
    assert "\n" not in record["reason"]
    if reason.startswith(("file vanished during", "file changed during")):
        # what was read is not what was listed: no size or hash stands for it, and the
        # next run redoes the task even if the file reads as it was recorded then
        assert (record["bytes"], record["sha256"]) == (0, ""), record
        part_path = next(p for p in (base / "out" / "parts").glob("*.json")
                         if rel in p.read_text())
        part = read_part(part_path)
        now = [InputRecord(i.relpath, i.bytes, i.sha256, i.status, i.reason)
               for i in part.inputs]
        check = resume.check_resume(part_path, part.task_key, part.config_sha256, now,
                                    base / "out")
        assert check.verdict is resume.Verdict.REDO, check
        assert check.reason == f"input {rel!r} changed or vanished while the last run read it"


def test_the_hostile_run_keeps_the_other_files_work(hostile_run):
    code, stdout, stderr, inputs, base = hostile_run
    assert code == 0 and "Traceback" not in stderr
    # the good file and its copy that reached conversion unchanged: converted (copies of
    # one file within one split are no overlap)
    for rel in ("CMU/01/good_poses.npz", "CMU/10/noext_good_poses.npz"):
        assert inputs[rel]["status"] == "ok" and inputs[rel]["clips"] == 2, inputs[rel]
        assert inputs[rel]["sha256"] == sha256_file(base / "archive" / rel)
    assert len(inputs) == 1 + len(ENTRIES) + len(MID_RUN)  # each one, nothing else
    assert validate_corpus(base / "out") == []


def test_a_member_without_npy_inflating_past_the_limit_is_refused_in_little_memory(tmp_path):
    bomb = tmp_path / "CMU" / "1" / "bomb_poses.npz"
    big = np.zeros((10_000, 156))  # 12 MiB of poses, about 12 KiB deflated
    for name in ("poses", "poses.npy"):  # refused alike, whatever its name
        write_members(bomb, rename={"poses": name}, replace={"poses": npy(big)})
        assert bomb.stat().st_size < 100_000
        tracemalloc.start()
        try:
            with pytest.raises(BadInput, match=r"array 'poses' is 12 MiB decompressed, more "
                                               r"than 8 MiB \(max_array_mb\)"):
                read_motion(bomb, root=tmp_path, limits=LIMITS)
            peak = tracemalloc.get_traced_memory()[1]
        finally:
            tracemalloc.stop()
        assert peak < 1 << 20, (name, peak)
    tracemalloc.start()  # the control: past a larger limit the poses are read (and counted)
    try:
        with pytest.raises(BadInput, match="key 'trans' has shape"):
            read_motion(bomb, root=tmp_path, limits=ReadLimits(max_array_bytes=64 << 20))
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak > big.nbytes


#: (how the second path is made from CMU/01/good_poses.npz, its path, the one line)
SPLIT_OVERLAPS = [
    ("symlink", "SFU/s1/link_poses.npz",
     "CMU/01/good_poses.npz (train) and SFU/s1/link_poses.npz (val) are the same file"),
    ("hard link", "HumanEva/S1/hard_poses.npz",
     "CMU/01/good_poses.npz (train) and HumanEva/S1/hard_poses.npz (val) are the same file"),
    ("copy", "Transitions_mocap/x/copy_poses.npz",
     "CMU/01/good_poses.npz (train) and Transitions_mocap/x/copy_poses.npz (test) are "
     "copies of the same bytes"),
]


@pytest.mark.parametrize("how, rel, message", SPLIT_OVERLAPS, ids=[s[0] for s in SPLIT_OVERLAPS])
def test_one_file_in_two_splits_is_refused_naming_both(models, tmp_path, how, rel, message):
    root = tmp_path / "archive"
    good = write_motion(root / "CMU" / "01" / "good_poses.npz")
    (root / rel).parent.mkdir(parents=True)
    {"symlink": lambda p: p.symlink_to(good), "hard link": lambda p: os.link(good, p),
     "copy": lambda p: shutil.copy(good, p)}[how](root / rel)
    code, _, err = cli(config_file(tmp_path, root, models, tmp_path / "out"))
    assert code == 2
    line = error_line(err)
    assert line.startswith(f"error: {root}: {message}: one motion would be in both splits"), line
    assert "remove one of them" in line and "key 'splits'" in line
    assert not (tmp_path / "out" / IN_PROGRESS).exists()  # refused before any work


def test_files_alike_only_in_size_or_in_one_split_are_no_overlap(tmp_path):
    root = tmp_path / "archive"
    good = write_motion(root / "CMU" / "01" / "good_poses.npz")
    other = write_motion(root / "SFU" / "s1" / "other_poses.npz", betas=np.ones(16))
    assert good.stat().st_size == other.stat().st_size  # the same size, other bytes
    shutil.copy(good, root / "CMU" / "02_poses.npz")  # a copy within the split
    rels = ["CMU/01/good_poses.npz", "SFU/s1/other_poses.npz", "CMU/02_poses.npz"]
    assert split_overlap(root, rels, load_split_table("amass")) is None
    shutil.copy(good, root / "SFU" / "s1" / "copy_poses.npz")  # the control
    assert "(train) and SFU/s1/copy_poses.npz (val) are copies of the same bytes" in \
        split_overlap(root, [*rels, "SFU/s1/copy_poses.npz"], load_split_table("amass"))
    skip = {"train": ["CMU"], "default": "skip"}  # a subset the table leaves out
    assert split_overlap(root, [*rels, "SFU/s1/copy_poses.npz"], load_split_table(skip)) is None


# ----------------------------------------------------------------- the output folder


@pytest.fixture(scope="module")
def finished(models, tmp_path_factory) -> tuple[Path, Path]:
    """(archive, corpus) of a finished run in two tasks: a good input (task 0, a shard)
    and one refused at reading (task 1, no shard)."""
    base = tmp_path_factory.mktemp("finished")
    root, out = base / "archive", base / "corpus"
    write_motion(root / "CMU" / "01" / "a_poses.npz")
    write_motion(root / "CMU" / "02" / "b_poses.npz", poses=np.zeros((100, 156), np.int8))
    code, _, err = cli(config_file(base, root, models, out))
    assert code == 0, err
    assert sorted(p.name for p in (out / "parts").iterdir()) == ["shard-00000.json",
                                                                 "shard-00001.json"]
    return root, out


def _remove(out: Path) -> None:
    shutil.rmtree(out)


def _replace(out: Path) -> None:
    out.rename(out.with_name(out.name + ".old"))
    out.mkdir()


def _after_first_task(patch, out, change):
    report, seen = runner._report_part, []

    def hook(outcome, bar):
        report(outcome, bar)
        if not seen:
            seen.append(outcome)
            change(out)

    patch.setattr(runner, "_report_part", hook)


def _while_converting(patch, out, change):
    (out / "parts" / "shard-00000.json").unlink()  # task 0 (a shard) is converted again
    convert_all = runner._convert_all

    def hook(*args):
        change(out)
        return convert_all(*args)

    patch.setattr(runner, "_convert_all", hook)


def _after_its_shard(patch, out, change):
    (out / "parts" / "shard-00000.json").unlink()  # task 0 (a shard) is converted again
    write_shard_file = runner.write_shard_file

    def hook(*args):
        entry = write_shard_file(*args)
        change(out)  # between the shard and its part-manifest
        return entry

    patch.setattr(runner, "write_shard_file", hook)


def _before_the_manifest(patch, out, change):
    build = runner.build_manifest

    def hook(*args):
        change(out)
        return build(*args)

    patch.setattr(runner, "build_manifest", hook)


def _read_only(patch, out, change):
    def read_only_open(path, *args, **kwargs):  # as the kernel answers for a ro mount
        raise OSError(errno.EROFS, os.strerror(errno.EROFS), str(path))

    patch.setattr(storage, "open", read_only_open, raising=False)


def _lock_is_a_folder(patch, out, change):
    (out / storage.LOCK_FILE).unlink(missing_ok=True)
    (out / storage.LOCK_FILE).mkdir()


REMOVED = "the output folder was removed or replaced during the run"
#: (case, hook, change of the folder, exit code, the one line, what is left at --output)
FOLDER = [
    ("removed after a task", _after_first_task, _remove, 1, REMOVED, "nothing"),
    ("replaced after a task", _after_first_task, _replace, 1, REMOVED, "an empty folder"),
    ("removed while a task converts", _while_converting, _remove, 1, REMOVED, "nothing"),
    ("removed after a shard is written", _after_its_shard, _remove, 1, REMOVED, "nothing"),
    ("removed before the manifest", _before_the_manifest, _remove, 1, REMOVED, "nothing"),
    ("read-only", _read_only, None, 2, "cannot write in the output folder (Read-only file "
     "system); make it writable or choose another --output", "the corpus"),
    ("a folder as the lock file", _lock_is_a_folder, None, 2, "cannot open the output "
     "folder's lock file (Is a directory); remove it or choose another --output", "the corpus"),
]


@pytest.mark.parametrize("case, hook, change, code, message, left", FOLDER,
                         ids=[f[0] for f in FOLDER])
def test_an_output_folder_gone_or_unwritable_stops_the_run_in_one_line(
        finished, models, tmp_path, monkeypatch, case, hook, change, code, message, left):
    root, corpus = finished
    out = tmp_path / "out"
    shutil.copytree(corpus, out)
    config = config_file(tmp_path, root, models, out)
    hook(monkeypatch, out, change)
    got, _, err = cli(config)
    assert got == code
    line = error_line(err)
    assert message in line and (str(out) in line), line
    if left == "nothing":  # never recreated by a later write
        assert not out.exists()
    elif left == "an empty folder":  # nothing written into the folder put in its place
        assert list(out.iterdir()) == []
        assert (tmp_path / "out.old" / "parts" / "shard-00000.json").is_file()
    else:
        monkeypatch.undo()
        assert validate_corpus(out) == []  # as it was


# ----------------------------------------------------------------- dask


def _closed_cluster():
    """A local Dask cluster (threads of this process) whose one worker has been closed."""
    distributed = pytest.importorskip("distributed")
    cluster = distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                       dashboard_address=None)
    with distributed.Client(cluster) as client:
        assert client.nthreads()
        cluster.scale(0)
        for _ in range(500):  # the scheduler takes a moment to see the worker go
            if not client.nthreads():
                break
            client.nthreads()  # a round trip to the scheduler, not a sleep
        assert not client.nthreads(), "the worker is still connected"
    return cluster


#: (case, options, exit code, the one line): "{scheduler}" is the cluster's address
DASK = [
    ("workers all closed", ["--no-worker-timeout", "0.5"], 1,
     "no Dask worker has been connected to the scheduler at {scheduler} for 0.5 s "
     "(--no-worker-timeout); 0 of 2 batches of tasks had finished, their shards are kept in "
     "{out}: start workers"),
    ("timeout nan", ["--no-worker-timeout", "nan"], 2,
     "--no-worker-timeout nan: expected a finite number of seconds above 0"),
    ("timeout zero", ["--no-worker-timeout", "0"], 2,
     "--no-worker-timeout 0.0: expected a finite number of seconds above 0"),
    ("connect timeout below 0", ["--connect-timeout", "-1"], 2,
     "--connect-timeout -1.0: expected a finite number of seconds above 0"),
]


@pytest.mark.parametrize("case, options, code, message", DASK, ids=[d[0] for d in DASK])
def test_dask_without_workers_stops_in_one_line_and_a_rerun_resumes(
        finished, models, tmp_path, case, options, code, message):
    pytest.importorskip("distributed")
    root, corpus = finished
    out = tmp_path / "out"
    shutil.copytree(corpus, out)
    (out / "parts" / "shard-00001.json").unlink()  # task 1 left to do
    config = config_file(tmp_path, root, models, out)
    cluster = _closed_cluster() if code == 1 else None
    scheduler = cluster.scheduler_address if cluster else "tcp://127.0.0.1:9"
    try:
        with no_hang(60):
            got, _, err = cli(config, "--backend", "dask", "--scheduler", scheduler, *options)
    finally:
        if cluster:
            cluster.close()
    assert got == code
    assert message.format(scheduler=scheduler, out=out) in error_line(err)
    shard = out / "shard-00000.parquet"
    assert sha256_file(shard) == sha256_file(corpus / shard.name)  # the finished work kept
    if code == 1:
        assert (out / IN_PROGRESS).exists()  # an unfinished run, as readers are told
        result = runner.run(load_config(config), progress=False)
        assert result.resumed_tasks == 1 and validate_corpus(out) == []
