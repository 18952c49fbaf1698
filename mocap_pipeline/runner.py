"""Plan -> tasks -> execute -> manifest, on one process, joblib workers or a Dask cluster.

- Plan: the sorted input files (or, with ``shard_order: mixed``, a seeded permutation of
  them within each split, one split per shard), grouped in order into tasks of about
  ``shard_frames`` output frames (estimated from the files' headers). The plan depends
  only on the inputs and the config, never on the worker count, so shards are the same
  however they are run.
- Execute: each task converts its files and writes one shard under a temporary name,
  renamed when complete, then a part-manifest ``parts/<shard>.json`` (also atomic).
- Resume: a task whose part-manifest records the same task key (config hash, package and
  schema version, every input's size and sha256), whose recorded inputs and config hash
  agree with the inputs' current size and sha256 and this config, and whose shard still
  has the recorded sha256 and clip count is not redone; any disagreement redoes the task
  with a warning saying why. ``force`` redoes everything.
- Failures: a killed worker process or a full disk is a RunFailure (exit 1) naming the
  file and the fix; finished shards and part-manifests stay, so a rerun resumes.
- Manifest: ``manifest.json`` is written last, from the part-manifests in task order.
Every worker runs torch and BLAS on one thread, so float results do not depend on how
many workers share the machine.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import re
import sys
import time
from collections import Counter
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from . import __version__
from .config import DATA_DIR, PipelineConfig
from .convert import Converter, load_pipeline_rig
from .errors import BadInput, ConfigError, PipelineError, RunFailure
from .files import sha256_file, write_json
from .records import InputRecord
from .regressor_choice import check_regressor_choice
from .regressors import REGRESSOR_DIR, load_joint_set, shipped_regressors
from .shards import FORMATS, IN_PROGRESS, SCHEMA_VERSION, build_manifest, write_shard
from .sources.amass import (
    display_relpath,
    entry_problem,
    header_frames,
    list_archive,
)
from .sources.splits import NOT_IN_TABLE, assign_split, load_split_table, split_problems
from .storage import (
    clean_temporaries,
    exclusive,
    is_remote,
    local_path,
    make_output_folder,
    other_corpus,
    remote_filesystem,
    remove_stale,
    staging_folder,
    upload,
    writing,
)

log = logging.getLogger("mocap_pipeline")


@dataclass(frozen=True)
class Task:
    """One shard's worth of inputs (relative paths, in sorted order)."""

    index: int
    relpaths: tuple[str, ...]
    estimated_frames: int

    @property
    def name(self) -> str:
        return f"shard-{self.index:05d}"


# ---------------------------------------------------------------------- planning


def estimate_frames(path: Path, cfg: PipelineConfig) -> int:
    """Output frames of one file, from its npz headers only (0 when unreadable or not a
    regular file: the reader reports a bad entry, not the planner)."""
    if not path.is_file():  # never open a FIFO, socket or device: it could block forever
        return 0
    try:
        frames, fps = header_frames(path)
    except BadInput:
        return 0
    fps = cfg.fps if fps is None else fps
    return int(frames * min(1.0, cfg.fps / max(fps, 1e-6)) * cfg.views_per_sequence)


def plan(cfg: PipelineConfig, root: str | Path | None = None) -> list[Task]:
    """Group the inputs into tasks of about ``cfg.shard_frames`` output frames: in sorted
    order, or with ``shard_order: mixed`` in the seeded order of ``mixed_order``."""
    root = Path(root or cfg.input)
    tasks: list[Task] = []
    group: list[str] = []
    total = 0
    relpaths = list_archive(root, cfg.follow_symlinks_outside)
    split = [""] * len(relpaths)  # sorted order: shards may straddle splits, as before
    if cfg.shard_order == "mixed":
        table = load_split_table(cfg.splits, cfg.source)
        relpaths = mixed_order(relpaths, cfg.seed, table)
        split = [_split_of(rel, table) for rel in relpaths]
    for k, rel in enumerate(relpaths):
        if group and split[k] != split[k - 1]:  # mixed: one split per shard
            tasks.append(Task(len(tasks), tuple(group), total))
            group, total = [], 0
        group.append(rel)
        total += estimate_frames(root / rel, cfg)
        if total >= cfg.shard_frames:
            tasks.append(Task(len(tasks), tuple(group), total))
            group, total = [], 0
    if group:
        tasks.append(Task(len(tasks), tuple(group), total))
    return tasks


def mixed_order(relpaths: Sequence[str], seed: int, splits: dict | None = None
                ) -> list[str]:
    """The inputs split by split (train, val, test, others; by the split table ``splits``)
    and, within a split, in a seeded pseudo-random order (by sha256 of the seed and the
    relative path): each shard then holds inputs of one split from across the archive
    (subsets, subjects), and the order depends only on the seed, the table and the paths
    (never on the listing order, the machine or the worker count)."""
    rank = {"train": 0, "val": 1, "test": 2}

    def key(rel: str) -> tuple[int, str, bytes]:
        split = _split_of(rel, splits)
        return (rank.get(split, 3), split,
                hashlib.sha256(f"shard-order\0{seed}\0{rel}".encode()).digest())

    return sorted(relpaths, key=key)


def _split_of(relpath: str, splits: dict | None) -> str:
    """The split of an input, from its subset (first path component), as ``convert``
    assigns it."""
    return assign_split(relpath.split("/", 1)[0] if "/" in relpath else "", splits)


def models_digest(folder: str | Path) -> str:
    """sha256 over every body-model file (relative path, size, sha256) under `folder`."""
    folder = Path(folder)
    h = hashlib.sha256()
    if folder.is_dir():
        for p in sorted(folder.rglob("*")):
            if p.is_file() and p.suffix in (".npz", ".pkl"):
                rel = p.relative_to(folder).as_posix()
                h.update(f"{rel}\0{p.stat().st_size}\0{sha256_file(p)}\0".encode())
    return h.hexdigest()


def resources_digest(cfg: PipelineConfig) -> str:
    """sha256 over the files the config's names resolve to: every shipped regressor, joint
    set, rig and split table, and any user file named by ``regressor``, ``rig``,
    ``joint_set`` or ``splits`` (with the YAML or matrix beside it)."""
    files = [p for d in (REGRESSOR_DIR, DATA_DIR) for p in sorted(d.rglob("*"))
             if p.is_file() and p.suffix in (".yaml", ".yml", ".npz", ".npy", ".json")]
    for value in (cfg.regressor, cfg.rig, cfg.joint_set, cfg.splits):
        if isinstance(value, str) and Path(value).is_file():
            p = Path(value)
            files += [q for q in sorted(p.parent.glob(p.stem + ".*"))
                      if q.suffix in (".yaml", ".yml", ".npz", ".npy")]
    h = hashlib.sha256()
    for p in files:
        h.update(f"{p.name}\0{sha256_file(p)}\0".encode())
    return h.hexdigest()


def preflight(cfg: PipelineConfig) -> dict:
    """Fail fast (ConfigError, exit 2) on settings that would make every input fail;
    returns the manifest's ``regressor`` block (see regressor_choice)."""
    where = cfg.source or "config"
    if not Path(cfg.body_models).is_dir():
        raise ConfigError(f"{where}: body_models {cfg.body_models!r} is not a folder")
    try:
        load_joint_set(cfg.joint_set)
        load_pipeline_rig(cfg.rig)
    except (PipelineError, ValueError, KeyError, OSError) as exc:
        raise ConfigError(f"{where}: {exc}") from None
    reg = cfg.regressor
    if Path(reg).suffix or "/" in reg:
        if not Path(reg).is_file():
            raise ConfigError(f"{where}: key 'regressor': file {reg} not found")
    elif reg != "kinematic" and not any(s == reg or s.startswith(reg + "_")
                                        for s in shipped_regressors()):
        raise ConfigError(f"{where}: key 'regressor' = {reg!r} is neither a shipped "
                          f"regressor ({', '.join(shipped_regressors())}), 'kinematic', nor "
                          "a file path")
    return check_regressor_choice(cfg)


def task_key(cfg_sha: str, inputs: Iterable[tuple[str, int, str]], models_sha: str = "") -> str:
    """Identity of a task's result: config, versions, body models and every input's bytes."""
    h = hashlib.sha256(f"{cfg_sha}\0{__version__}\0{SCHEMA_VERSION}\0{models_sha}".encode())
    for rel, size, sha in inputs:
        h.update(f"\0{rel}\0{size}\0{sha}".encode())
    return h.hexdigest()


# ---------------------------------------------------------------------- execution

def _entry(root: Path, rel: str, follow_symlinks_outside: bool) -> InputRecord:
    """An input's record before conversion: its size and sha256, or skipped with the reason
    it cannot be read (the record then has size 0 and no hash)."""
    problem = entry_problem(root, rel, follow_symlinks_outside)
    if problem is None:
        try:
            return InputRecord(rel, (root / rel).stat().st_size, sha256_file(root / rel))
        except OSError as error:
            problem = f"cannot read the file ({error.strerror})"
    return InputRecord(display_relpath(rel), 0, "", status="skipped", reason=problem)


def _load_part(path: Path) -> dict | None:
    """The part-manifest at `path`, None when there is none, {} when it is unreadable."""
    if not path.exists():
        return None
    try:
        part = json.loads(path.read_text())
    except (OSError, ValueError):
        return {}
    return part if isinstance(part, dict) else {}


def _resume_problem(part: dict | None, key: str, cfg_sha: str, entries: Sequence[InputRecord],
                    out: Path) -> str | None:
    """Why a task's part-manifest cannot be reused as it is, or None when it can ("" when
    there is no part at all: nothing to warn about). The part is checked against the
    inputs it names (their current size and sha256), the config hash and its shard; the
    task key alone would trust whatever the part says of its inputs."""
    if part is None:
        return ""
    recorded = part.get("inputs")
    if not isinstance(recorded, list) or not all(isinstance(i, dict) for i in recorded):
        return "its part-manifest is unreadable or lists no inputs"
    names = [i.get("relpath") for i in recorded]
    if names != [e.relpath for e in entries]:
        return "its part-manifest lists other inputs than the plan gives this task"
    for old, now in zip(recorded, entries, strict=True):
        if (old.get("bytes"), old.get("sha256")) != (now.bytes, now.sha256):
            return (f"input {now.relpath!r} is not what its part-manifest records "
                    f"({old.get('bytes')} bytes, sha256 {str(old.get('sha256'))[:12]}...; "
                    f"now {now.bytes} bytes, {now.sha256[:12] or 'unreadable'}...)")
        if now.status == "skipped" and old.get("status") != "skipped":
            return f"input {now.relpath!r} is recorded as ok but cannot be read now"
    if part.get("config_sha256", cfg_sha) != cfg_sha:  # older parts: the task key has it
        return "its part-manifest was made with another config"
    if part.get("task_key") != key:
        return "the body models, regressors, rigs or package version changed"
    return _shard_problem(part.get("shard"), recorded, out)


def _shard_problem(shard, inputs: list[dict], out: Path) -> str | None:
    """Why a part's shard entry does not match its shard file and its inputs, or None."""
    try:
        clips = sum(int(i.get("clips") or 0) for i in inputs)
        frames = sum(int(i.get("frames") or 0) for i in inputs)
        if shard is None:
            return None if clips == 0 else "its part-manifest has clips but no shard"
        p = out / shard["path"]
        size, sha = int(shard["bytes"]), str(shard["sha256"])
        counts = (int(shard["clips"]), int(shard["frames"]))
    except (TypeError, KeyError, ValueError):
        return "its part-manifest's shard entry or clip counts are malformed"
    if Path(shard["path"]).name != shard["path"] or not p.is_file():
        return f"its shard {shard['path']} is missing"
    if counts != (clips, frames):
        return (f"its shard entry says {counts[0]} clips / {counts[1]} frames, its inputs "
                f"{clips} / {frames}")
    if p.stat().st_size != size or sha256_file(p) != sha:
        return f"its shard {shard['path']} differs from the sha256 its part-manifest records"
    return None


def run_batch(cfg: PipelineConfig, tasks: Sequence[Task], root: str, out: str,
              force: bool = False, models_sha: str = "") -> list[dict]:
    """Run tasks one after the other in this process with one Converter, so the body
    models and regressors load once per batch; returns their part-manifests."""
    converter = Converter(cfg)
    return [run_task(converter, t, root, out, force, models_sha) for t in tasks]


def run_task(converter: Converter, task: Task, root: str, out: str, force: bool = False,
             models_sha: str = "") -> dict:
    """Convert one task's inputs into one shard; returns its part-manifest (a dict)."""
    import torch
    from threadpoolctl import threadpool_limits

    cfg = converter.cfg
    root_p, out_p = Path(root), Path(out)
    part_path = out_p / "parts" / f"{task.name}.json"
    entries = [_entry(root_p, rel, cfg.follow_symlinks_outside) for rel in task.relpaths]
    cfg_sha = cfg.sha256()
    key = task_key(cfg_sha, [(e.relpath, e.bytes, e.sha256) for e in entries], models_sha)
    previous = _load_part(part_path)
    problem = None if force else _resume_problem(previous, key, cfg_sha, entries, out_p)
    if not force and problem is None:
        return dict(previous, resumed=True)
    t0 = time.perf_counter()
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        with threadpool_limits(1):
            conv = converter
            clips, inputs = [], []
            for rel, entry in zip(task.relpaths, entries, strict=True):
                if entry.status == "ok":
                    c, entry = conv.convert(root_p, rel, entry.sha256)
                    clips.extend(c)
                inputs.append(entry.to_dict())
    finally:
        torch.set_num_threads(threads)
    shard_path = out_p / f"{task.name}{FORMATS[cfg.format][0]}"
    shard = None
    with writing(shard_path):
        if clips:
            info = write_shard(shard_path, clips, cfg.format, joint_set=conv.joint_set.name,
                               joint_names=list(conv.joint_set.names),
                               extra={"config_sha256": cfg_sha, "task": task.name})
            shard = {"path": shard_path.name, "format": cfg.format, **info}
        elif shard_path.exists():
            shard_path.unlink()  # an old shard of this task from an earlier run
    part = {"task": task.name, "index": task.index, "task_key": key, "inputs": inputs,
            "config_sha256": cfg_sha, "shard": shard,
            "source_frames": sum(r["source_frames"] for r in inputs),
            "seconds": round(time.perf_counter() - t0, 3)}
    with writing(part_path):
        write_json(part_path, part)
    return dict(part, resumed=False, redone_because=problem or None)


def _batches(tasks: list[Task], workers: int) -> list[list[Task]]:
    """Consecutive runs of tasks, two per worker: each batch loads the body models once, and
    several batches per worker keep the workers evenly loaded."""
    count = min(len(tasks), 2 * max(1, workers))
    edges = [round(i * len(tasks) / count) for i in range(count + 1)]
    return [tasks[a:b] for a, b in zip(edges[:-1], edges[1:], strict=False) if b > a]


def _run_all(cfg: PipelineConfig, tasks: list[Task], root: str, out: str, workers: int,
             backend: str, scheduler: str | None, force: bool, models_sha: str,
             connect_timeout_s: float = 10.0) -> Iterator[dict]:
    """Yield part-manifests as tasks (in one process) or batches (on workers) finish."""
    if backend == "dask":
        try:
            from distributed import Client, KilledWorker, as_completed
        except ImportError:
            raise ConfigError("--backend dask needs the cluster extra: "
                              "pip install 'mocap-pipeline[cluster]'") from None
        if not scheduler:
            raise ConfigError("--backend dask needs --scheduler ADDRESS (e.g. tcp://host:8786)")
        try:
            client = Client(scheduler, timeout=connect_timeout_s)
        except (OSError, TimeoutError) as exc:
            raise ConfigError(f"cannot reach the Dask scheduler at {scheduler} within "
                              f"{connect_timeout_s:g} s ({type(exc).__name__}); check the "
                              "address and that the scheduler runs (--connect-timeout to "
                              "wait longer)") from None
        with client:
            workers = len(client.scheduler_info().get("workers", {})) or workers
            futures = [client.submit(run_batch, cfg, batch, root, out, force, models_sha,
                                     pure=False, key=f"mocap-{cfg.sha256()[:12]}-{batch[0].name}")
                       for batch in _batches(tasks, workers)]
            try:
                for fut in as_completed(futures):
                    yield from fut.result()
            except KilledWorker as exc:
                raise RunFailure(_killed_message(out, f"Dask: {exc}")) from None
        return
    if backend != "joblib":
        raise ConfigError(f"unknown backend {backend!r}; use joblib or dask")
    if workers <= 1:
        converter = Converter(cfg)
        for t in tasks:
            yield run_task(converter, t, root, out, force, models_sha)
        return
    from joblib import Parallel, delayed
    from joblib.externals.loky.process_executor import TerminatedWorkerError

    parallel = Parallel(n_jobs=workers, backend="loky", return_as="generator_unordered")
    try:
        for parts in parallel(delayed(run_batch)(cfg, batch, root, out, force, models_sha)
                              for batch in _batches(tasks, workers)):
            yield from parts
    except TerminatedWorkerError as exc:
        codes = re.search(r"exit codes of the workers are (\{.*?\})", str(exc))
        raise RunFailure(_killed_message(out, f"exit codes {codes.group(1)}" if codes
                                         else "exit code unknown")) from None


def _killed_message(out: str, how: str) -> str:
    """The one-line error of a run whose worker process died."""
    return (f"a worker process was killed while writing {out} ({how}; the out-of-memory "
            "killer, or a kill by hand); the finished shards are kept: rerun the same "
            "command to resume (with fewer --workers if memory is short)")


@dataclass
class RunResult:
    """What a run made: its manifest, where it is, how long it took, how many tasks were
    resumed, and the warnings it printed about its input."""

    manifest: dict
    manifest_path: Path
    seconds: float
    resumed_tasks: int
    warnings: list[str] = field(default_factory=list)

    @property
    def skipped(self) -> int:
        return self.manifest["totals"]["inputs_skipped"]

    def failure(self, max_skipped_fraction: float) -> str | None:
        """Why this run counts as failed (no clip at all, or more than the allowed share of
        its inputs skipped), or None."""
        t = self.manifest["totals"]
        unused = sum(1 for i in self.manifest["inputs"]
                     if (i.get("reason") or "").startswith(NOT_IN_TABLE))
        if t["clips"] == 0:
            return (f"the run produced no clip: all {t['inputs']} input(s) were skipped or "
                    "gave no placeable clip (reasons above)")
        # files the split table leaves out on purpose are not failures
        used, failed = t["inputs"] - unused, t["inputs_skipped"] - unused
        if used and failed / used > max_skipped_fraction:
            return (f"{failed} of {used} inputs "
                    f"({100 * failed / used:.0f} %) were skipped, more "
                    f"than max_skipped_fraction = {max_skipped_fraction:g} (reasons above)")
        return None


def run(cfg: PipelineConfig, workers: int = 1, backend: str = "joblib",
        scheduler: str | None = None, force: bool = False, progress: bool | None = None,
        strict: bool = False, connect_timeout_s: float = 10.0,
        overwrite: bool = False) -> RunResult:
    """Run a whole pipeline: every input accounted for, shards and manifest written.

    overwrite: replace a corpus of another config in the output folder (refused otherwise).
    strict: an input that does not look like an archive's top level (see
    ``sources.splits.split_problems``) is a ConfigError instead of a warning."""
    root = Path(cfg.input)
    remote = remote_filesystem(cfg.output) if is_remote(cfg.output) else None
    out = staging_folder(cfg.output) if remote else local_path(cfg.output)
    if not root.is_dir():
        raise ConfigError(f"input root {root} is not a folder; set 'input' in "
                          f"{cfg.source or 'the config'} or pass --input")
    make_output_folder(out)
    with exclusive(out):
        other = other_corpus(out, cfg.sha256())
        if other and not overwrite:
            raise ConfigError(f"{other}; pass --overwrite to replace it, or choose another "
                              "--output")
        if other:  # its manifest must not describe the half-new shards of this run
            (out / "manifest.json").unlink()
        return _run_locked(cfg, root, out, remote, workers, backend, scheduler, force,
                           progress, strict, connect_timeout_s)


def _run_locked(cfg: PipelineConfig, root: Path, out: Path, remote, workers: int,
                backend: str, scheduler: str | None, force: bool, progress: bool | None,
                strict: bool, connect_timeout_s: float) -> RunResult:
    clean_temporaries(out)
    regressor = preflight(cfg)
    t0 = time.perf_counter()
    tasks = plan(cfg, root)
    if not tasks:
        raise ConfigError(f"{root}: no .npz files found under the input root")
    relpaths = [rel for t in tasks for rel in t.relpaths]
    warnings = split_problems(root, relpaths, load_split_table(cfg.splits, cfg.source))
    for line in warnings:
        log.warning("warning: %s", line)
    if warnings and strict:
        raise ConfigError(f"--strict: {warnings[0]}")
    with writing(out / IN_PROGRESS):
        write_json(out / IN_PROGRESS, {"started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                                       "pid": os.getpid(), "inputs": len(relpaths)})
    remove_stale(out, {t.name for t in tasks}, FORMATS[cfg.format][0])
    bar = _progress(tasks, progress)
    parts = []
    models_sha = models_digest(cfg.body_models) + resources_digest(cfg)
    try:
        for part in _run_all(cfg, tasks, str(root), str(out), workers, backend, scheduler,
                             force, models_sha, connect_timeout_s):
            parts.append(part)
            _report_part(part, bar)
            if part.get("redone_because"):
                warnings.append(f"{part['task']}: redone: {part['redone_because']}")
                log.warning("warning: %s", warnings[-1])
    except ConfigError:
        if not parts:  # nothing was written: the folder is as it was
            (out / IN_PROGRESS).unlink(missing_ok=True)
        raise
    if bar is not None:
        bar.close()
    parts.sort(key=lambda p: p["index"])
    manifest = build_manifest(cfg, parts, load_joint_set(cfg.joint_set), regressor)
    path = out / "manifest.json"
    with writing(path):
        write_json(path, manifest)
    (out / IN_PROGRESS).unlink(missing_ok=True)
    if remote:  # shards and parts first, the manifest last
        names = [s["path"] for s in manifest["shards"]] + \
            [f"parts/{p['task']}.json" for p in parts] + ["manifest.json"]
        upload(out, remote[0], remote[1], names)
        log.info("uploaded %d files to %s", len(names), cfg.output)
    return RunResult(manifest, path, time.perf_counter() - t0,
                     sum(1 for p in parts if p.get("resumed")), warnings)


def _report_part(part: dict, bar) -> None:
    """One finished task: a step of the bar, or a log line."""
    if bar is not None:
        bar.update(len(part["inputs"]))
        return
    frames = part["shard"]["frames"] if part["shard"] else 0
    log.info("%s: %d inputs, %d frames, %s%s", part["task"], len(part["inputs"]), frames,
             part["shard"]["path"] if part["shard"] else "no shard",
             " (resumed)" if part.get("resumed") else f" in {part['seconds']:.1f} s")


def _progress(tasks: list[Task], progress: bool | None):
    if progress is None:
        progress = sys.stderr.isatty()
    if not progress:
        return None
    from tqdm import tqdm

    return tqdm(total=sum(len(t.relpaths) for t in tasks), unit="file", desc="inputs",
                file=sys.stderr)


def summary_table(result: RunResult) -> str:
    """The final human summary: inputs by status and reason, clips, frames, speed."""
    m = result.manifest
    t = m["totals"]
    reasons = Counter(i["reason"] for i in m["inputs"] if i["status"] != "ok")
    lines = [f"inputs: {t['inputs']} ({t['inputs_ok']} ok, {t['inputs_skipped']} skipped)"]
    lines += [f"  skipped {n} x {r}" for r, n in sorted(reasons.items())]
    lines.append(f"{'split':<8}{'clips':>8}{'frames':>12}")
    for split, s in sorted(t["per_split"].items()):
        lines.append(f"{split:<8}{s['clips']:>8}{s['frames']:>12}")
    fps = t["source_frames"] / result.seconds if result.seconds > 0 else 0.0
    lines.append(f"shards: {len(m['shards'])} ({m['config']['format']}), clips {t['clips']}, "
                 f"frames {t['frames']}, source frames {t['source_frames']}, "
                 f"{result.seconds:.1f} s, {fps:,.0f} source frames/s"
                 + (f", {result.resumed_tasks} task(s) resumed" if result.resumed_tasks else ""))
    return "\n".join(lines)
