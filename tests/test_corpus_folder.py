"""What every kind of corpus shares with the runner: the output folder's lock, the
in-progress marker until the manifest is written, and the executor chosen in one place."""

from __future__ import annotations

import json

import numpy as np
import pytest

import mocap_pipeline.targets as targets
from mocap_pipeline.backends import DaskCluster, InProcess, JoblibWorkers, executor
from mocap_pipeline.cli import main
from mocap_pipeline.errors import ConfigError
from mocap_pipeline.options import RunOptions
from mocap_pipeline.shards import IN_PROGRESS, validate_corpus
from mocap_pipeline.storage import exclusive
from tests.test_h36m import fake_positions


@pytest.fixture
def data_3d(tmp_path):
    path = tmp_path / "data_3d_h36m.npz"
    np.savez(path, positions_3d=np.array(fake_positions(frames=20), dtype=object))
    return path


def test_a_target_conversion_waits_for_no_one_and_overwrites_nothing(data_3d, tmp_path,
                                                                     capsys):
    out = tmp_path / "corpus"
    out.mkdir()
    with exclusive(out):  # another run holds the folder
        assert main(["h36m", "--data-3d", str(data_3d), "--output", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "another run (pid " in err and "is writing here" in err
    assert sorted(p.name for p in out.iterdir()) == [".mocap-pipeline.lock"]
    assert main(["h36m", "--data-3d", str(data_3d), "--output", str(out)]) == 0  # released


def test_a_target_corpus_is_marked_in_progress_until_its_manifest(data_3d, tmp_path,
                                                                 monkeypatch):
    out, seen = tmp_path / "corpus", []
    write = targets.write_shard_file

    def spy(path, *args, **kwargs):
        seen.append(((out / IN_PROGRESS).is_file(), (out / "manifest.json").exists()))
        return write(path, *args, **kwargs)

    monkeypatch.setattr(targets, "write_shard_file", spy)
    manifest = targets.write_h36m_corpus(data_3d, out, clips_per_shard=3)
    # 2 subjects x 2 actions x 4 cameras, a sequence's 4 clips in one shard
    assert len(manifest["shards"]) == len(seen) == 4
    assert all(marked and not listed for marked, listed in seen)
    assert not (out / IN_PROGRESS).exists() and validate_corpus(out) == []
    assert json.loads((out / "manifest.json").read_text()) == manifest


def test_a_target_conversion_that_fails_leaves_the_folder_as_it_was(tmp_path, capsys):
    out = tmp_path / "corpus"
    pos = fake_positions(subjects=("S1", "S42"), frames=20)  # the rig has no S42 cameras
    np.savez(tmp_path / "d.npz", positions_3d=np.array(pos, dtype=object))
    assert main(["h36m", "--data-3d", str(tmp_path / "d.npz"), "--output", str(out)]) == 2
    assert "no cameras for subject S42" in capsys.readouterr().err
    assert sorted(p.name for p in out.iterdir()) == [".mocap-pipeline.lock"]


def test_the_executor_is_the_one_the_options_ask_for(tmp_path):
    out = str(tmp_path)
    assert isinstance(executor(RunOptions(), out, "k"), InProcess)
    assert isinstance(executor(RunOptions(workers=0), out, "k"), InProcess)
    joblib = executor(RunOptions(workers=3), out, "k")
    assert isinstance(joblib, JoblibWorkers) and joblib.workers == 3
    dask = executor(RunOptions(backend="dask", scheduler="tcp://h:1", workers=3,
                               connect_timeout_s=0.5), out, "k")
    assert isinstance(dask, DaskCluster) and dask.connect_timeout_s == 0.5
    with pytest.raises(ConfigError, match="needs --scheduler"):
        executor(RunOptions(backend="dask"), out, "k")
    with pytest.raises(ConfigError, match="unknown backend 'spark'; use joblib or dask"):
        executor(RunOptions(backend="spark"), out, "k")


def test_in_process_each_result_comes_as_its_task_ends():
    done = []

    def job(batch):  # one converter for the whole batch, results one by one
        for task in batch:
            done.append(task)
            yield task * 10

    results = InProcess().map(job, [1, 2, 3])
    assert next(results) == 10 and done == [1]  # the bar moves before task 2 starts
    assert list(results) == [20, 30] and done == [1, 2, 3]
