"""The write-time mix (``shard_order: mixed``): a seeded permutation of the inputs over the
shards, and a corpus whose bytes are the same with 1 or 2 workers, on Dask and after a
resume."""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

import pytest

from mocap_pipeline.config import load_config
from mocap_pipeline.runner import mixed_order, plan, run
from mocap_pipeline.sources.amass import list_archive
from mocap_pipeline.sources.splits import load_split_table

SUBSETS = ("CMU", "KIT", "SFU")


def digest(folder: Path) -> dict:
    """sha256 of every shard, and the manifest without the run's locations."""
    out = {p.name: hashlib.sha256(p.read_bytes()).hexdigest()
           for p in sorted(folder.glob("shard-*"))}
    m = json.loads((folder / "manifest.json").read_text())
    for key in ("input", "output", "body_models"):
        m["config"].pop(key)
    return out | {"manifest": m}


@pytest.fixture(scope="module")
def mixed(tmp_path_factory, demo_archive, model_dir):
    """(config path, reference corpus) of three subsets of the demo archive, mixed, in
    shards of about 250 frames, made with one worker."""
    root = tmp_path_factory.mktemp("mixed")
    for subset in SUBSETS:
        shutil.copytree(demo_archive / subset, root / "amass" / subset)
    path = root / "mixed.yaml"
    path.write_text(f"input: amass\nbody_models: {model_dir}\noutput: ref\nrig: h36m\n"
                    "views_per_sequence: 1\nshard_frames: 250\nseed: 7\n"
                    "shard_order: mixed\n")
    run(load_config(path), workers=1, progress=False)
    return path, root / "ref"


def test_plan_follows_the_seeded_order(mixed):
    cfg = load_config(mixed[0])
    listed = list_archive(cfg.input)
    table = load_split_table(cfg.splits)
    tasks = plan(cfg)
    flat = [rel for task in tasks for rel in task.relpaths]
    assert sorted(flat) == listed and flat != listed
    assert flat == mixed_order(listed[::-1], 7, table)   # whatever order paths come in
    assert mixed_order(listed, 8, table) != flat         # another seed, another order
    subsets = [{rel.split("/")[0] for rel in task.relpaths} for task in tasks]
    assert max(len(s) for s in subsets) >= 2             # shards mix subsets
    # ... of one split each (the split the run recorded for each input), train first
    manifest = json.loads((mixed[1] / "manifest.json").read_text())
    split = {i["relpath"]: i["split"] for i in manifest["inputs"] if i["status"] == "ok"}
    per_task = [{split[r] for r in t.relpaths if r in split} for t in tasks]
    assert all(len(s) <= 1 for s in per_task) and {"train", "val"} <= set().union(*per_task)
    seen = [s.pop() for s in per_task if s]
    assert seen == sorted(seen, key=["train", "val", "test"].index)
    sorted_cfg = load_config(mixed[0], shard_order="sorted")
    assert [r for t in plan(sorted_cfg) for r in t.relpaths] == listed
    assert sorted_cfg.sha256() != cfg.sha256()


def test_mixed_corpus_is_the_same_with_two_workers_and_on_dask(mixed):
    path, reference = mixed
    two = path.parent / "two"
    run(load_config(path, output=str(two)), workers=2, progress=False)
    assert digest(two) == digest(reference)
    distributed = pytest.importorskip("distributed")
    dask = path.parent / "dask"
    # in-process (threads): the same tasks through the scheduler, without starting
    # processes that import torch (the runner tests cover worker processes)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster:
        run(load_config(path, output=str(dask)), backend="dask",
            scheduler=cluster.scheduler_address, progress=False)
    assert digest(dask) == digest(reference)


def test_mixed_corpus_resumes_to_the_same_bytes(mixed):
    path, reference = mixed
    out = path.parent / "resumed"
    shutil.copytree(reference, out)
    shards = sorted(out.glob("shard-*"))
    assert len(shards) >= 3
    shards[0].write_bytes(shards[0].read_bytes()[:100])   # damaged: redone
    shards[-1].unlink()                                    # lost: redone
    result = run(load_config(path, output=str(out)), progress=False)
    assert result.resumed_tasks == len(shards) - 2
    assert digest(out) == digest(reference)
