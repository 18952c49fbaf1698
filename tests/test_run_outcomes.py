"""Runs that fail say so, unfinished corpora are flagged, labels are honest, and the small
things a user trips over (issue: runs that fail say so)."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import warnings
from pathlib import Path

import h5py
import pyarrow.parquet as pq
import pytest
import yaml

from mocap_pipeline.cli import main
from mocap_pipeline.config import load_config
from mocap_pipeline.errors import ConfigError
from mocap_pipeline.loader import Corpus, SyntheticDataWarning
from mocap_pipeline.runner import run
from mocap_pipeline.shards import FRAME_ARRAYS, IN_PROGRESS
from mocap_pipeline.shards.schema import CLIP_COLUMNS

REPO = Path(__file__).resolve().parents[1]


def run_cli(*args: str) -> int:
    return main([*map(str, args)])


def copy_corpus(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    return dst


# ----------------------------------------------------------------- failures as failures


def test_run_with_every_input_skipped_fails_and_the_corpus_is_empty(workspace, tmp_path,
                                                                    capsys):
    empty = tmp_path / "no_models"
    empty.mkdir()
    out = tmp_path / "out"
    code = run_cli("run", workspace / "parquet.yaml", "--body-models", empty, "--output", out,
                   "--no-progress")
    err = capsys.readouterr().err
    assert code == 1
    assert "the run produced no clip: all 16 input(s) were skipped" in err
    assert run_cli("validate", out) == 1
    assert "empty corpus" in capsys.readouterr().out
    assert run_cli("inspect", out) == 0
    assert "empty corpus: no clip (16 input(s)" in capsys.readouterr().out


def test_more_skips_than_allowed_fail_the_run(workspace, tmp_path, capsys):
    cfg = tmp_path / "strict_share.yaml"
    cfg.write_text((workspace / "parquet.yaml").read_text()
                   .replace("input: amass", f"input: {workspace / 'amass'}")
                   .replace("body_models: models", f"body_models: {workspace / 'models'}")
                   + "max_skipped_fraction: 0.1\n")
    code = run_cli("run", cfg, "--output", tmp_path / "out", "--no-progress")
    assert code == 1  # the demo skips 3 of 16 inputs (19 %)
    assert "3 of 16 inputs (19 %) were skipped, more than max_skipped_fraction = 0.1" in \
        capsys.readouterr().err
    # the share is a judgement of the run, not of its output: same config hash
    assert load_config(cfg).sha256() == load_config(workspace / "parquet.yaml").sha256()


def test_input_one_level_too_high_is_named(workspace, tmp_path, capsys):
    top = tmp_path / "data"
    shutil.copytree(workspace / "amass" / "CMU", top / "amass" / "CMU")
    code = run_cli("run", workspace / "parquet.yaml", "--input", top, "--output",
                   tmp_path / "out", "--strict", "--no-progress")
    assert code == 2
    err = capsys.readouterr().err
    assert "no subset folder (amass) is named in the split table" in err
    assert f"one level deeper, at {top / 'amass'}" in err
    assert not (tmp_path / "out" / "manifest.json").exists()


def test_input_one_level_too_deep_warns_and_names_the_parent(workspace, tmp_path, caplog):
    subset = tmp_path / "amass" / "CMU"
    shutil.copytree(workspace / "amass" / "CMU" / "01", subset / "01")
    cfg = load_config(workspace / "parquet.yaml", input=str(subset),
                      output=str(tmp_path / "out"))
    result = run(cfg, progress=False)
    assert len(result.warnings) == 1
    assert f"one level higher, at {tmp_path / 'amass'}" in result.warnings[0]
    assert "every clip would be in 'train'" in caplog.text  # logged as a warning


def test_a_split_without_inputs_is_a_warning(workspace, tmp_path):
    archive = tmp_path / "amass"
    shutil.copytree(workspace / "amass" / "CMU", archive / "CMU")
    cfg = load_config(workspace / "parquet.yaml", input=str(archive),
                      output=str(tmp_path / "out"))
    warnings = run(cfg, progress=False).warnings
    assert any("split 'val' gets no input" in w and "SFU" in w for w in warnings)
    assert any("split 'test' gets no input" in w for w in warnings)
    assert run_cli("run", workspace / "parquet.yaml", "--input", archive, "--output",
                   tmp_path / "strict", "--strict", "--no-progress") == 2


# ----------------------------------------------------------------- unfinished corpora


def test_a_corpus_mid_rewrite_is_refused_or_flagged(parquet_corpus, tmp_path, capsys):
    out = copy_corpus(parquet_corpus[0], tmp_path / "c")
    (out / IN_PROGRESS).write_text("{}")
    assert run_cli("validate", out) == 1
    assert "in_progress: a run is writing this corpus or was interrupted" in \
        capsys.readouterr().out
    assert run_cli("inspect", out) == 0
    captured = capsys.readouterr()
    assert "warning:" in captured.err and "last finished run" in captured.err
    assert run_cli("report", out) == 0
    assert "last finished run" in capsys.readouterr().err
    with pytest.raises(ConfigError, match="interrupted"):
        Corpus(out)


def test_validate_puts_the_summary_first_and_caps_the_list(parquet_corpus, tmp_path, capsys):
    out = copy_corpus(parquet_corpus[0], tmp_path / "c")
    for i in range(25):
        (out / f"shard-9{i:04d}.parquet").write_bytes(b"stray")
    assert run_cli("validate", out) == 1
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == f"{out}: 25 problem(s) (full check)"
    assert len(lines) == 1 + 20 + 1 and lines[-1].startswith("... and 5 more")
    assert run_cli("validate", out, "--max-problems", "0") == 1
    assert len(capsys.readouterr().out.splitlines()) == 26


def test_a_run_is_marked_until_its_manifest_is_written_and_its_bar_ends_full(
        workspace, tmp_path, monkeypatch, capsys):
    import mocap_pipeline.runner as runner

    seen = []

    def spy(*args, **kwargs):
        seen.append((tmp_path / "out" / IN_PROGRESS).is_file())
        return build(*args, **kwargs)

    build = runner.build_manifest
    monkeypatch.setattr(runner, "build_manifest", spy)
    run(load_config(workspace / "parquet.yaml", output=str(tmp_path / "out")), progress=True)
    assert seen == [True] and not (tmp_path / "out" / IN_PROGRESS).exists()
    err = capsys.readouterr().err  # the bar counts input files, its total and its steps
    assert "16/16" in err and "file" in err


# ----------------------------------------------------------------- honest labels


def test_synthetic_corpora_say_so(parquet_corpus, hdf5_corpus):
    import mocap_pipeline.loader.corpus as loader_mod

    loader_mod._warn_synthetic.cache_clear()  # other tests may have opened them already
    for folder, _ in (parquet_corpus, hdf5_corpus):
        m = json.loads((folder / "manifest.json").read_text())
        assert m["synthetic_body_models"] is True and "SYNTHETIC" in m["notice"]
        assert all(i["synthetic_model"] for i in m["inputs"] if i["status"] == "ok")
        with pytest.warns(SyntheticDataWarning, match="not SMPL"):
            Corpus(folder)
        with warnings.catch_warnings():
            warnings.simplefilter("error", SyntheticDataWarning)
            Corpus(folder, splits="val")  # once per folder: the second loader is quiet


def _as_if_real(src: Path, dst: Path) -> Path:
    """A copy of a corpus whose manifest's label says real body models made it (shards and
    input rows are the same: only the corpus-level label differs)."""
    folder = copy_corpus(src, dst)
    m = json.loads((folder / "manifest.json").read_text())
    m["synthetic_body_models"] = False
    m.pop("notice")
    (folder / "manifest.json").write_text(json.dumps(m, indent=1))
    return folder


def test_every_reader_says_synthetic_in_one_clean_line_and_only_then(parquet_corpus,
                                                                     tmp_path, capsys):
    """validate, inspect, report (and its page), export: a corpus of the synthetic
    models gets one ``note:`` line on stderr (no Python warning, no source line); the same
    corpus labelled real gets none, and its page says nothing of it."""
    synthetic = copy_corpus(parquet_corpus[0], tmp_path / "synthetic")
    real = _as_if_real(parquet_corpus[0], tmp_path / "real")
    for folder in (synthetic, real):
        capsys.readouterr()
        commands = [("validate", folder), ("inspect", folder),
                    ("report", folder, "--fresh-windows", "0", "--previews", "0", "--out",
                     folder.parent / (folder.name + "_page")),
                    ("export", folder, "--format", "npz", "--output",
                     folder.parent / (folder.name + "_npz"))]
        for command in commands:
            assert run_cli(*command) == 0, command
            err = capsys.readouterr().err
            notes = [line for line in err.splitlines() if "SYNTHETIC" in line]
            if folder is synthetic:
                assert notes == [f"note: {folder}: built with the project's SYNTHETIC body "
                                 "models (not SMPL): for trying the tool and testing, never "
                                 "for research results"], (command, err)
            else:
                assert notes == [], (command, err)
            assert "Warning" not in err and "warnings.warn" not in err, (command, err)
        page = (folder.parent / (folder.name + "_page") / "index.html").read_text()
        assert ('id="synthetic"' in page) == (folder is synthetic)
        assert ("SYNTHETIC" in page) == (folder is synthetic)


def test_demo_announces_its_broken_files_and_does_not_pair_real_data_with_fakes(
        model_dir, tmp_path, capsys):
    shutil.copytree(model_dir, tmp_path / "demo" / "models")  # the slow part, done already
    assert run_cli("demo", "--output", tmp_path / "demo") == 0
    said = capsys.readouterr()
    out = said.out
    assert "3 deliberately broken files" in out
    # the run's notice (stderr), not repeated by the closing line, which points to it
    assert "SYNTHETIC body models (not SMPL)" in said.err
    assert "SYNTHETIC" not in out and "(the note above: these are synthetic)" in out
    assert "--input ROOT --output DIR" not in out and "--body-models MODELS_DIR" in out


def test_hdf5_datasets_carry_the_units_of_the_parquet_fields(parquet_corpus, hdf5_corpus):
    pq_schema = pq.read_schema(next(parquet_corpus[0].glob("shard-*.parquet")))
    pq_units = {f.name: (f.metadata or {}).get(b"unit", b"").decode() for f in pq_schema}
    with h5py.File(next(hdf5_corpus[0].glob("shard-*.h5")), "r") as f:
        for column in CLIP_COLUMNS:
            unit = f["clips"][column.name].attrs.get("unit", "")
            assert unit == pq_units[column.name], column.name
        for name in FRAME_ARRAYS:
            if name in f["frames"]:
                assert f["frames"][name].attrs["unit"] == pq_units[name] != ""
    assert pq_units["joints_2d"] == "px" and pq_units["camera_t"] == "m"


# ----------------------------------------------------------------- small things


def test_a_closed_pipe_ends_quietly(parquet_corpus):
    proc = subprocess.Popen([sys.executable, "-m", "mocap_pipeline.cli", "inspect", "--json",
                             str(parquet_corpus[0])], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE)
    proc.stdout.close()  # like `| head`, gone before the command writes
    assert proc.wait(timeout=60) == 0
    assert b"Traceback" not in proc.stderr.read()


def test_unreachable_dask_scheduler_is_a_clear_usage_error(workspace, tmp_path, capsys):
    pytest.importorskip("distributed")
    code = run_cli("run", workspace / "parquet.yaml", "--output", tmp_path / "out",
                   "--backend", "dask", "--scheduler", "tcp://127.0.0.1:9", "--connect-timeout",
                   "2", "--no-progress")
    assert code == 2
    assert "cannot reach the Dask scheduler at tcp://127.0.0.1:9" in capsys.readouterr().err
    assert not (tmp_path / "out" / IN_PROGRESS).exists()


def test_demo_help_explains_every_option(capsys):
    with pytest.raises(SystemExit):
        main(["demo", "--help"])
    text = capsys.readouterr().out
    assert "worker processes" in text and "redo every task" in text


def test_other_tools_read_the_corpus_as_the_readme_says(parquet_corpus):
    """The README's recipes: a glob of shard files (manifest.json sits beside them)."""
    folder = parquet_corpus[0]
    frames = parquet_corpus[1].manifest["totals"]["frames"]
    pattern = str(folder / "shard-*.parquet")
    pd = pytest.importorskip("pandas")
    df = pd.concat([pd.read_parquet(p) for p in sorted(folder.glob("shard-*.parquet"))])
    assert int(df["num_frames"].sum()) == frames
    pl = pytest.importorskip("polars")
    assert pl.scan_parquet(pattern).select(pl.col("num_frames").sum()).collect().item() == \
        frames
    duckdb = pytest.importorskip("duckdb")
    got = duckdb.sql(f"SELECT sum(num_frames) FROM '{pattern}'").fetchall()[0][0]
    assert int(got) == frames


def test_validate_shows_progress_when_asked(parquet_corpus, capsys):
    assert run_cli("validate", parquet_corpus[0], "--progress") == 0
    assert "validate" in capsys.readouterr().err


# ----------------------------------------------------------------- CI of other projects


def test_validate_json_reports_file_check_and_message(parquet_corpus, tmp_path, capsys):
    assert run_cli("validate", parquet_corpus[0], "--json") == 0
    report = json.loads(capsys.readouterr().out)
    assert report["ok"] is True and report["problems"] == []
    assert report["totals"]["clips"] == parquet_corpus[1].manifest["totals"]["clips"]
    out = copy_corpus(parquet_corpus[0], tmp_path / "c")
    shard = out / parquet_corpus[1].manifest["shards"][0]["path"]
    shard.write_bytes(shard.read_bytes()[:-100])
    assert run_cli("validate", out, "--json") == 1
    report = json.loads(capsys.readouterr().out)
    assert report["ok"] is False
    row = next(r for r in report["problems"] if r["check"] == "size")
    assert row["file"] == str(shard) and "manifest says" in row["message"]


def _rewrite_with_a_changed_schema(shard: Path) -> None:
    table = pq.read_table(shard)
    changed = table.drop_columns(["camera_p"]).replace_schema_metadata(table.schema.metadata)
    pq.write_table(changed, shard)


def test_schema_only_catches_a_changed_schema_without_reading_frames(parquet_corpus,
                                                                     tmp_path, monkeypatch,
                                                                     capsys):
    import mocap_pipeline.shards.manifest as manifest_mod

    def no_data(*args, **kwargs):
        raise AssertionError("schema-only validation read shard data")

    monkeypatch.setattr(manifest_mod, "read_shard_data", no_data)
    monkeypatch.setattr(pq, "read_table", no_data)
    assert run_cli("validate", parquet_corpus[0], "--schema-only") == 0
    assert "OK (schema-only check)" in capsys.readouterr().out

    out = copy_corpus(parquet_corpus[0], tmp_path / "c")
    monkeypatch.undo()
    first = parquet_corpus[1].manifest["shards"][0]
    _rewrite_with_a_changed_schema(out / first["path"])
    m = json.loads((out / "manifest.json").read_text())
    m["shards"][0]["bytes"] = (out / first["path"]).stat().st_size  # only the schema differs
    (out / "manifest.json").write_text(json.dumps(m))
    monkeypatch.setattr(manifest_mod, "read_shard_data", no_data)
    monkeypatch.setattr(pq, "read_table", no_data)
    assert run_cli("validate", out, "--schema-only") == 1
    text = capsys.readouterr().out
    assert f"{out / first['path']}: schema: columns differ from schema: missing ['camera_p']" \
        in text


def test_schema_command_writes_files_a_consumer_can_pin(tmp_path, capsys):
    import pyarrow as pa

    from mocap_pipeline.shards import arrow_schema, manifest_schema

    assert run_cli("schema", "--format", "arrow", "--out", tmp_path / "a", "--joints", "17") \
        == 0
    written = pa.ipc.read_schema(pa.py_buffer((tmp_path / "a" / "shard.arrow-schema")
                                              .read_bytes()))
    assert written.equals(arrow_schema(17, False))
    assert json.loads((tmp_path / "a" / "manifest.schema.json").read_text()) == \
        manifest_schema()
    assert run_cli("schema", "--out", tmp_path / "j") == 0
    shard = json.loads((tmp_path / "j" / "shard.schema.json").read_text())
    names = [c["name"] for c in shard["clip_columns"]]
    assert names == [c.name for c in CLIP_COLUMNS]
    assert {"name": "joints_2d", "shape": ["T", 17, 2], "unit": "px", "optional": False} in \
        shard["frame_arrays"]


def test_pre_commit_hook_runs_the_schema_check(parquet_corpus):
    hooks = yaml.safe_load((REPO / ".pre-commit-hooks.yaml").read_text())
    hook = next(h for h in hooks if h["id"] == "mocap-pipeline-validate")
    command = hook["entry"].split() + hook.get("args", [])
    assert command[:2] == ["mocap-pipeline", "validate"] and "--schema-only" in command
    assert hook["pass_filenames"] is False
    assert main(command[1:] + [str(parquet_corpus[0])]) == 0
    assert hook["language"] == "python"


def test_version_on_both_tools_and_validate_of_no_folder_is_a_usage_error(tmp_path, capsys):
    from mocap_pipeline import __version__
    from uplift.cli import main as uplift_main

    for tool, name in ((main, "mocap-pipeline"), (uplift_main, "uplift")):
        with pytest.raises(SystemExit) as done:
            tool(["--version"])
        assert done.value.code == 0
        assert capsys.readouterr().out.startswith(f"{name} {__version__}")
    assert run_cli("validate", tmp_path / "nowhere") == 2   # the README's exit-code rules
    err = capsys.readouterr().err
    assert err.startswith(f"error: {tmp_path / 'nowhere'}: no such folder") and \
        err.count("\n") == 1


def test_every_option_of_both_tools_says_what_it_is():
    """``--help`` has a line of text for every option and argument of every command."""
    import argparse

    from mocap_pipeline.cli.parser import build_parser
    from uplift.cli import _parser

    missing = []
    for tool, parser in (("mocap-pipeline", build_parser()), ("uplift", _parser())):
        sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
        for name, command in sub.choices.items():
            for action in command._actions:
                if isinstance(action, argparse._HelpAction) or action.help == argparse.SUPPRESS:
                    continue
                if not (action.help or "").strip():
                    flag = "/".join(action.option_strings) or action.dest
                    missing.append(f"{tool} {name} {flag}")
    assert missing == []
