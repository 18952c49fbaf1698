"""Part-manifests as typed records: what the runner wrote reads back to the same bytes, and
a part that is not one is redone with its reason, never trusted and never a crash."""

from __future__ import annotations

import json
import shutil

import pytest

from mocap_pipeline.corpus_folder import write_part
from mocap_pipeline.parts import read_part
from mocap_pipeline.resume import Verdict, check_resume, input_entry


def test_every_part_the_runner_wrote_reads_back_to_its_bytes(parquet_corpus, tmp_path):
    folder = parquet_corpus[0]
    paths = sorted((folder / "parts").glob("shard-*.json"))
    assert len(paths) >= 3  # several tasks, one of them may have no shard
    for path in paths:
        part = read_part(path)
        written = write_part(tmp_path, part)
        assert written.read_bytes() == path.read_bytes(), path.name
        # the typed view agrees with the JSON it came from
        raw = json.loads(path.read_text())
        assert part.task == path.stem and part.index == raw["index"]
        assert [i.relpath for i in part.inputs] == [i["relpath"] for i in raw["inputs"]]
        assert part.clips == sum(i["clips"] for i in raw["inputs"])
        if raw["shard"] is not None:
            assert part.shard.sha256 == raw["shard"]["sha256"]
            assert (folder / part.shard.path).stat().st_size == part.shard.bytes


def _task(parquet_corpus, workspace, tmp_path):
    """A copy of the corpus, the first part (as JSON) and what a rerun would check it with."""
    out = tmp_path / "c"
    shutil.copytree(parquet_corpus[0], out)
    path = out / "parts" / "shard-00000.json"
    part = json.loads(path.read_text())
    entries = [input_entry(workspace / "amass", i["relpath"], False) for i in part["inputs"]]
    return out, path, part, (part["task_key"], part["config_sha256"], entries, out)


def _set_first_input(key, value):
    return lambda part: part["inputs"][0].update({key: value})


#: (edit of the part's JSON, words of the reason the task is redone for)
MALFORMED = [
    (lambda part: part.update(inputs={"a": 1}), "unreadable or lists no inputs"),
    (lambda part: part["inputs"][0].pop("clips"), "other keys than this version writes"),
    (_set_first_input("source_fps_hz", 50.0), "other keys than this version writes"),
    (_set_first_input("clips", "3"), "shard entry or clip counts are malformed"),
    (_set_first_input("bytes", True), "input records are malformed"),
    (_set_first_input("sha256", None), "input records are malformed"),
    (lambda part: part.update(shard=["shard-00000.parquet"]), "shard entry"),
    (lambda part: part["shard"].update(clips=1.5), "shard entry or clip counts"),
    (lambda part: part["shard"].pop("sha256"), "shard entry or clip counts"),
    (lambda part: part.update(index="0"), "'index' is malformed"),
    (lambda part: part.update(task_key=None), "'task_key' is malformed"),
    (lambda part: part.update(resumed=True), "other keys than a part's (resumed)"),
    (lambda part: part.pop("task"), "other keys than a part's (task)"),
]


@pytest.mark.parametrize("edit, reason", MALFORMED)
def test_a_malformed_part_is_redone_with_its_reason(parquet_corpus, workspace, tmp_path,
                                                   edit, reason):
    out, path, part, now = _task(parquet_corpus, workspace, tmp_path)
    edit(part)
    path.write_text(json.dumps(part))
    check = check_resume(path, *now)
    assert check.verdict is Verdict.REDO and check.part is None, check
    assert reason in check.reason, check.reason


@pytest.mark.parametrize("content", [b"\xff\xfe not utf-8", b"{not json", b"[]", b"null"])
def test_a_part_that_is_no_json_object_is_redone(parquet_corpus, workspace, tmp_path,
                                                content):
    out, path, part, now = _task(parquet_corpus, workspace, tmp_path)
    path.write_bytes(content)
    check = check_resume(path, *now)
    assert check.verdict is Verdict.REDO
    assert check.reason == "its part-manifest is unreadable or lists no inputs"


def test_no_part_is_a_new_task_and_an_intact_one_is_reused(parquet_corpus, workspace,
                                                          tmp_path):
    out, path, part, now = _task(parquet_corpus, workspace, tmp_path)
    check = check_resume(path, *now)
    assert check.verdict is Verdict.REUSE and check.part.to_dict() == part
    path.unlink()
    assert check_resume(path, *now) == type(check)(Verdict.NEW)  # nothing to warn about


def test_an_older_part_without_its_config_hash_is_reused_as_written(parquet_corpus,
                                                                   workspace, tmp_path):
    out, path, part, now = _task(parquet_corpus, workspace, tmp_path)
    del part["config_sha256"]  # parts of older versions: the task key has the config
    path.write_text(json.dumps(part))
    check = check_resume(path, *now)
    assert check.verdict is Verdict.REUSE and check.part.config_sha256 is None
    assert check.part.to_dict() == part  # nothing added that the part did not say
