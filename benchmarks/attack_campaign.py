"""The attack campaign of issue 13, repeated on synthetic data (not part of the test suite).

On the demo's synthetic archive and models (written to a temporary folder) it measures:

- kill -9 of a whole run (its process group) at a random moment, then a rerun: is the
  resumed corpus byte-identical (shards and manifest) to an uninterrupted run?
- a worker process killed by SIGKILL in a 2-worker run: one-line message, exit 1, and a
  rerun that resumes to the same bytes;
- single-byte flips in shards (Parquet and HDF5): does ``validate`` catch each, and does
  the loader (``Corpus``, sha256 verify on) refuse each?
- manifest edits (one per field class, then random numeric leaves): does ``validate``
  (with ``--inputs``) catch each?
- two runs started on one folder: is the second refused (exit 2) and the first valid?
- a full disk (a small tmpfs; needs root, else skipped): exit 1 with one line, finished
  shards intact, a rerun after making room resumes to the same bytes;
- then issue 20's surfaces with random cases (``attack_surfaces.py``: checkpoints, resume,
  recipe values, predict inputs, archive entries, the output folder, plausibility;
  ``--no-surfaces`` skips them).

It prints one line per figure, e.g. ``kill -9: 4 of 4 resumed byte-identical``.

    python benchmarks/attack_campaign.py            # ~2 minutes on a 2-core VM
    python benchmarks/attack_campaign.py --kills 26 --flips 100 --edits 50 --concurrent 10
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import platform
import random
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

from mocap_pipeline.config import load_config
from mocap_pipeline.errors import ConfigError
from mocap_pipeline.files import sha256_file
from mocap_pipeline.loader import Corpus, SyntheticDataWarning
from mocap_pipeline.runner import run
from mocap_pipeline.shards import validate_corpus
from mocap_pipeline.synthetic import write_all, write_demo_archive

sys.path.insert(0, str(Path(__file__).resolve().parent))
import attack_surfaces  # noqa: E402 - the sibling module, run as a script

CONFIG = attack_surfaces.CONFIG   # the demo corpus's pipeline config ({fmt}: the format)


def cli(config: Path, out: Path, *extra: str) -> subprocess.Popen:
    """`mocap-pipeline run` in a new session (so a kill reaches its workers too)."""
    return subprocess.Popen([sys.executable, "-m", "mocap_pipeline.cli", "run", str(config),
                             "--output", str(out), "--no-progress", *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            start_new_session=True, text=True)


def finish(proc: subprocess.Popen, timeout: float = 600) -> tuple[int, str, str]:
    """(exit code, stdout, stderr) of a finished run."""
    out, err = proc.communicate(timeout=timeout)
    return proc.returncode, out, err


def same_corpus(a: Path, b: Path) -> bool:
    """Shards byte-identical and manifests equal but for the output path they record."""
    def manifest(folder: Path) -> dict:
        m = json.loads((folder / "manifest.json").read_text())
        return dict(m, config=dict(m["config"], output=""))

    names = sorted(p.name for p in a.glob("shard-*"))
    if names != sorted(p.name for p in b.glob("shard-*")) or not (b / "manifest.json").is_file():
        return False
    return manifest(a) == manifest(b) and all(
        (a / n).read_bytes() == (b / n).read_bytes() for n in names)


def one_error_line(err: str) -> str | None:
    """The run's single `error:` line when stderr has exactly one and no traceback."""
    lines = [line for line in err.splitlines() if line.startswith("error:")]
    return lines[0] if len(lines) == 1 and "Traceback" not in err else None


# ---------------------------------------------------------------------- attacks


def kill_runs(config: Path, reference: Path, work: Path, trials: int, seconds: float,
              rng: random.Random) -> str:
    identical = mid_run = 0
    for trial in range(trials):
        out = work / f"kill-{trial}"
        proc = cli(config, out)
        time.sleep(rng.uniform(0.3, 0.8 * seconds))  # a run is seldom faster than that
        if proc.poll() is None:
            mid_run += 1
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        code, _, _ = finish(cli(config, out))
        identical += code == 0 and same_corpus(reference, out)
        shutil.rmtree(out)
    return (f"kill -9: {identical} of {trials} resumed byte-identical ({mid_run} killed "
            "mid-run, the others had finished)")


def descendants(pid: int) -> list[int]:
    """Process ids below `pid` (from /proc)."""
    children: dict[int, list[int]] = {}
    for entry in Path("/proc").iterdir():
        with contextlib.suppress(OSError, ValueError, IndexError):
            stat = (entry / "stat").read_text()
            children.setdefault(int(stat.rsplit(")", 1)[1].split()[1]), []).append(
                int(entry.name))
    out, todo = [], [pid]
    while todo:
        for child in children.get(todo.pop(), []):
            out.append(child)
            todo.append(child)
    return out


def is_worker(pid: int) -> bool:
    with contextlib.suppress(OSError):
        return b"popen_loky_posix" in Path(f"/proc/{pid}/cmdline").read_bytes()
    return False


def kill_workers(config: Path, reference: Path, work: Path, trials: int,
                 rng: random.Random) -> str:
    clear = identical = 0
    for trial in range(trials):
        out = work / f"worker-{trial}"
        proc = cli(config, out, "--workers", "2")
        deadline = time.time() + 120
        workers: list[int] = []
        while proc.poll() is None and not workers and time.time() < deadline:
            workers = [p for p in descendants(proc.pid) if is_worker(p)]
            time.sleep(0.05)
        time.sleep(rng.uniform(0.0, 1.0))
        if workers:
            with contextlib.suppress(ProcessLookupError):
                os.kill(rng.choice(workers), signal.SIGKILL)
        code, _, err = finish(proc)
        line = one_error_line(err)
        clear += code == 1 and line is not None and "a worker process was killed" in line
        code, _, _ = finish(cli(config, out, "--workers", "2"))
        identical += code == 0 and same_corpus(reference, out)
        shutil.rmtree(out)
    return (f"killed worker: {clear} of {trials} ended in one line with exit 1, {identical} "
            f"of {trials} resumed byte-identical")


def flip_bytes(corpus: Path, fmt: str, trials: int, rng: random.Random) -> list[str]:
    shards = sorted(corpus.glob("shard-*"))
    caught = refused = 0
    for _ in range(trials):
        shard = rng.choice(shards)
        data = bytearray(shard.read_bytes())
        at = rng.randrange(len(data))
        original = data[at]
        data[at] ^= rng.randrange(1, 256)
        shard.write_bytes(bytes(data))
        caught += bool(validate_corpus(corpus))
        try:
            Corpus(corpus, splits=None)
        except ConfigError:
            refused += 1
        data[at] = original
        shard.write_bytes(bytes(data))
    return [f"validate caught {caught} of {trials} byte flips ({fmt})",
            f"loader refused {refused} of {trials} byte-flipped corpora ({fmt})"]


def _first(m: dict, status: str) -> dict:
    return next(i for i in m["inputs"] if i["status"] == status)


def _skipped_as_ok(m: dict) -> None:
    i = _first(m, "skipped")
    i.update(status="ok", reason=None)
    m["totals"]["inputs_ok"] += 1
    m["totals"]["inputs_skipped"] -= 1


#: one edit per field class of the manifest (issue 13, point 4)
FIELD_EDITS = {
    "dropped ok input": lambda m: m["inputs"].remove(_first(m, "ok")),
    "skipped input marked ok": _skipped_as_ok,
    "input sha256": lambda m: _first(m, "ok").update(sha256="0" * 64),
    "input bytes": lambda m: _first(m, "ok").update(bytes=_first(m, "ok")["bytes"] + 1),
    "totals.frames": lambda m: m["totals"].update(frames=m["totals"]["frames"] + 1),
    "totals.per_split": lambda m: next(iter(m["totals"]["per_split"].values())).update(
        clips=10**6),
    "config.fps": lambda m: m["config"].update(fps=25.0),
    "placement.margin_px": lambda m: m["config"]["placement"].update(margin_px=-1e9),
    "schema_version": lambda m: m.update(schema_version="9.9"),
    "joint_set.root": lambda m: m["joint_set"].update(root=7),
    "joint_set flips": lambda m: m["joint_set"].update(flip_left=m["joint_set"]["flip_right"],
                                                       flip_right=m["joint_set"]["flip_left"]),
    "joint_set.parents": lambda m: m["joint_set"]["parents"].__setitem__(3, 1),
    "shard sha256": lambda m: m["shards"][0].update(sha256="0" * 64),
    "shard clips": lambda m: m["shards"][0].update(clips=m["shards"][0]["clips"] + 1),
}


def numeric_leaves(value, path=()):
    """(path, value) of every int or float in a JSON document (bools excluded)."""
    if isinstance(value, dict):
        for k, v in value.items():
            yield from numeric_leaves(v, (*path, k))
    elif isinstance(value, list):
        for k, v in enumerate(value):
            yield from numeric_leaves(v, (*path, k))
    elif isinstance(value, int | float) and not isinstance(value, bool):
        yield path, value


def edit_manifests(corpus: Path, archive: Path, trials: int, rng: random.Random) -> str:
    text = (corpus / "manifest.json").read_text()
    leaves = list(numeric_leaves(json.loads(text)))
    edits = list(FIELD_EDITS.items())
    for _ in range(trials):
        path, value = rng.choice(leaves)
        changed = value + rng.choice([-1, 1]) * max(1, abs(value))
        edits.append(("/".join(map(str, path)), _set_leaf(path, changed)))
    missed = []
    try:
        for name, edit in edits:
            m = json.loads(text)
            edit(m)
            (corpus / "manifest.json").write_text(json.dumps(m))
            if not validate_corpus(corpus, inputs_root=archive):
                missed.append(name)
    finally:
        (corpus / "manifest.json").write_text(text)
    return (f"validate caught {len(edits) - len(missed)} of {len(edits)} manifest edits "
            f"({len(FIELD_EDITS)} field classes, {trials} random numeric leaves)"
            + (f"; missed: {', '.join(missed)}" if missed else "")
            + (" (validate never trusts placement.margin_px: it checks against the "
               "package's margin, so that edit changes nothing)"
               if "placement.margin_px" in missed else ""))


def _set_leaf(path: tuple, value):
    def edit(m):
        target = m
        for k in path[:-1]:
            target = target[k]
        target[path[-1]] = value
    return edit


def concurrent_runs(config: Path, other: Path, work: Path, trials: int,
                    rng: random.Random) -> str:
    """Two runs started together on one folder (the second up to 0.5 s later, every other
    trial with the other shard format): one must be refused, the other finish valid."""
    refused = valid = 0
    for trial in range(trials):
        out = work / f"two-{trial}"
        first = cli(config, out)
        time.sleep(rng.uniform(0.0, 0.5))
        second = cli(other if trial % 2 else config, out)
        results = [finish(first), finish(second)]
        codes = sorted(code for code, _, _ in results)
        refused += codes == [0, 2] and any(code == 2 and "another run (pid" in err
                                           for code, _, err in results)
        valid += validate_corpus(out) == []
        shutil.rmtree(out)
    return (f"concurrent runs: {refused} of {trials} pairs had one run refused (exit 2, "
            f"'another run (pid N)') and one finished; {valid} of {trials} corpora valid")


def full_disk(config: Path, reference: Path, work: Path) -> str:
    if os.geteuid() != 0:
        return "full disk: skipped (mounting a small tmpfs needs root)"
    mount = work / "small-disk"
    mount.mkdir()
    corpus_bytes = sum(p.stat().st_size for p in reference.glob("shard-*"))
    size = corpus_bytes // 2
    try:
        subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(mount)],
                       check=True, capture_output=True)
    except (OSError, subprocess.CalledProcessError):
        return "full disk: skipped (cannot mount a tmpfs here)"
    try:
        out = mount / "corpus"
        code, _, err = finish(cli(config, out))
        line = one_error_line(err) or ""
        parts = [json.loads(p.read_text()) for p in (out / "parts").glob("*.json")]
        intact = sum(1 for p in parts if p["shard"] and
                     sha256_file(out / p["shard"]["path"]) == p["shard"]["sha256"])
        subprocess.run(["mount", "-o", f"remount,size={4 * corpus_bytes + (1 << 20)}",
                        str(mount)], check=True, capture_output=True)
        code2, summary, _ = finish(cli(config, out))
        resumed = re.search(r"(\d+) task\(s\) resumed", summary)
        same = code2 == 0 and same_corpus(reference, out)
        said = ("one line naming the file and 'no space left'" if "no space left" in line
                else f"NOT the expected message: {line or err.strip()[-200:]!r}")
        return (f"full disk ({size:,}-byte tmpfs): exit {code}, {said}; {intact} finished "
                f"shard(s) intact; after making room the rerun exited {code2}, "
                f"{'byte-identical' if same else 'NOT identical'}"
                f" ({resumed.group(1) if resumed else 0} task(s) resumed)")
    finally:
        subprocess.run(["umount", str(mount)], capture_output=True)


# ---------------------------------------------------------------------- main


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--kills", type=int, default=3, help="kill -9 trials")
    ap.add_argument("--worker-kills", type=int, default=1, help="killed-worker trials")
    ap.add_argument("--flips", type=int, default=10, help="byte flips per shard format")
    ap.add_argument("--edits", type=int, default=10, help="random manifest leaf edits "
                    "(besides one edit per field class)")
    ap.add_argument("--concurrent", type=int, default=2, help="two-runs-on-one-folder trials")
    ap.add_argument("--no-full-disk", action="store_true", help="skip the tmpfs trial")
    ap.add_argument("--no-surfaces", action="store_true",
                    help="skip issue 20's surfaces (attack_surfaces.py)")
    attack_surfaces.add_arguments(ap)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    warnings.simplefilter("ignore", SyntheticDataWarning)  # every corpus here is synthetic
    rng = random.Random(args.seed)
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="attack-") as tmp:
        work = Path(tmp)
        write_all(work / "models")
        archive = write_demo_archive(work / "amass")
        configs = {}
        for fmt in ("parquet", "hdf5"):
            configs[fmt] = work / f"{fmt}.yaml"
            configs[fmt].write_text(CONFIG.format(archive=archive, models=work / "models",
                                                  fmt=fmt))
        start = time.perf_counter()
        code, _, err = finish(cli(configs["parquet"], work / "reference"))
        seconds = time.perf_counter() - start
        if code != 0:
            raise SystemExit(f"the reference run failed: {err}")
        reference = work / "reference"
        run(load_config(configs["hdf5"], output=str(work / "reference-hdf5")), progress=False)
        print(f"machine: {platform.machine()}, {os.cpu_count()} cores, Python "
              f"{platform.python_version()}; demo archive, one uninterrupted run "
              f"{seconds:.1f} s")
        lines = [kill_runs(configs["parquet"], reference, work, args.kills, seconds, rng)]
        print(lines[-1], flush=True)
        if args.worker_kills:
            lines.append(kill_workers(configs["parquet"], reference, work, args.worker_kills,
                                      rng))
            print(lines[-1], flush=True)
        for fmt, folder in (("parquet", reference), ("hdf5", work / "reference-hdf5")):
            scratch = work / f"flips-{fmt}"
            shutil.copytree(folder, scratch)
            for line in flip_bytes(scratch, fmt, args.flips, rng):
                print(line, flush=True)
        print(edit_manifests(work / "flips-parquet", archive, args.edits, rng), flush=True)
        print(concurrent_runs(configs["parquet"], configs["hdf5"], work, args.concurrent, rng),
              flush=True)
        if not args.no_full_disk:
            print(full_disk(configs["parquet"], reference, work), flush=True)
        if not args.no_surfaces:
            ws = attack_surfaces.prepare(work, archive, work / "models", reference)
            for line in attack_surfaces.surfaces(ws, attack_surfaces.counts_from(args), rng):
                print(line, flush=True)
    print(f"campaign: {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
