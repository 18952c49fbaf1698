"""Plan -> tasks -> execute -> manifest, on one process, joblib workers or a Dask cluster.

- Plan: the sorted input files (or, with ``shard_order: mixed``, a seeded permutation of
  them within each split, one split per shard), grouped in order into tasks of about
  ``shard_frames`` output frames (estimated from the files' headers). The plan depends
  only on the inputs and the config, never on the worker count, so shards are the same
  however they are run.
- Execute: each task converts its files and writes one shard under a temporary name,
  renamed when complete, then a part-manifest ``parts/<shard>.json`` (also atomic).
- Resume (``resume``): a task whose part-manifest stands for it (same task key, inputs,
  config and shard) is not redone; any disagreement redoes the task with a warning
  saying why. ``force`` redoes everything.
- Backends (``backends``): this process, joblib workers or a Dask cluster, chosen from
  the run's ``RunOptions``; the converter is the one of the config's corpus kind
  (``convert.converter_for``).
- Failures: a killed worker process or a full disk is a RunFailure (exit 1) naming the
  file and the fix; finished shards and part-manifests stay, so a rerun resumes. An
  output folder removed or replaced during the run stops it (exit 1) before the next
  shard or part-manifest and before the manifest (``storage.check_folder``).
- Manifest: ``manifest.json`` is written last, from the part-manifests in task order.
Every worker runs torch and BLAS on one thread, so float results do not depend on how
many workers share the machine.
"""

from __future__ import annotations

import dataclasses
import hashlib
import logging
import sys
import time
from collections import Counter
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .backends import executor
from .config import PipelineConfig
from .convert import converter_for, load_pipeline_rig, world_block
from .corpus_folder import (
    mark_in_progress,
    publish_manifest,
    unmark,
    write_part,
    write_shard_file,
)
from .errors import BadInput, ConfigError, PipelineError
from .kinds import ArchiveConverter
from .options import RunOptions
from .parts import PartManifest
from .records import Clip, InputRecord, WorldClip
from .regressor_choice import check_regressor_choice
from .regressors import load_joint_set, shipped_regressors
from .resume import (
    Verdict,
    check_resume,
    input_entry,
    models_digest,
    resources_digest,
    task_key,
)
from .shards import FORMATS, build_manifest
from .sources.amass import entry_problem, header_frames, is_shape_only_name, list_archive
from .sources.splits import (
    NOT_IN_TABLE,
    load_split_table,
    split_of_input,
    split_overlap,
    split_problems,
)
from .storage import (
    FolderIdentity,
    check_folder,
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


def estimate_frames(path: Path, cfg: PipelineConfig, converter: ArchiveConverter) -> int:
    """Output frames of one file, from its npz headers only (0 when unreadable or not a
    regular file: the reader reports a bad entry, not the planner).

    Parameters
    ----------
    path : Path, the input file
    cfg : PipelineConfig, its ``fps`` stands in for a header without a rate
    converter : ArchiveConverter, of the config's corpus kind (it knows what it stores)
    """
    if not path.is_file():  # never open a FIFO, socket or device: it could block forever
        return 0
    try:
        frames, fps = header_frames(path)
    except BadInput:
        return 0
    return converter.planned_frames(frames, cfg.fps if fps is None else fps)


def plan(cfg: PipelineConfig, root: str | Path | None = None) -> list[Task]:
    """Group the inputs into tasks of about ``cfg.shard_frames`` output frames: in sorted
    order, or with ``shard_order: mixed`` in the seeded order of ``mixed_order``.

    Parameters
    ----------
    cfg : PipelineConfig, the run's config (inputs, rate, views, shard size, order, seed)
    root : str or Path or None, the archive root (None: ``cfg.input``)
    """
    root = Path(root or cfg.input)
    converter = converter_for(cfg)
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
        total += estimate_frames(root / rel, cfg, converter)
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
    return split_of_input(relpath, splits)


def check_split_overlap(cfg: PipelineConfig, root: Path, relpaths: Sequence[str],
                        table: dict) -> None:
    """ConfigError (exit 2) when one file is an input of two splits (``split_overlap``):
    among the entries that will be read as motions (not shape-only files, not entries the
    reader refuses by their kind or place)."""
    readable = [rel for rel in relpaths if not is_shape_only_name(rel.rsplit("/", 1)[-1])
                and entry_problem(root, rel, cfg.follow_symlinks_outside) is None]
    overlap = split_overlap(root, readable, table)
    if overlap:
        raise ConfigError(overlap)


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


# ---------------------------------------------------------------------- execution


@dataclass(frozen=True)
class TaskOutcome:
    """One task's part-manifest, and whether it was resumed or redone (and why).

    Parameters
    ----------
    part : PartManifest
        What the task wrote (or had written, when resumed).
    resumed : bool
        The part-manifest on disk stood for the task: nothing was converted.
    redone_because : str or None
        Why a part-manifest on disk did not stand for the task, when it was redone.
    """

    part: PartManifest
    resumed: bool
    redone_because: str | None = None


@dataclass(frozen=True)
class TaskJob:
    """The tasks of a run, batch by batch, in any process (a picklable ``backends.Job``):
    one converter per batch, so the body models and regressors load once per batch."""

    cfg: PipelineConfig
    root: str
    out: str
    force: bool = False
    models_sha: str = ""
    folder: FolderIdentity | None = None

    def __call__(self, tasks: Sequence[Task]) -> Iterator[TaskOutcome]:
        converter = converter_for(self.cfg)
        for t in tasks:
            yield run_task(converter, t, self.root, self.out, force=self.force,
                           models_sha=self.models_sha, folder=self.folder)


def run_task(converter: ArchiveConverter, task: Task, root: str, out: str, *,
             force: bool = False, models_sha: str = "",
             folder: FolderIdentity | None = None) -> TaskOutcome:
    """Convert one task's inputs into one shard, unless its part-manifest stands for it.

    Parameters
    ----------
    converter : ArchiveConverter
        The converter of the run's corpus kind (its ``cfg`` is the run's config).
    task : Task
        The task of the plan.
    root, out : str
        The archive root and the (local) corpus folder.
    force : bool
        Convert even when the part-manifest stands for the task.
    models_sha : str
        The body models' and resources' digests (``resume.models_digest`` and
        ``resources_digest``), part of the task key.
    folder : FolderIdentity or None
        The locked output folder's identity (``storage.exclusive``): nothing is written
        once `out` is another folder or none (RunFailure). None: not checked.
    """
    cfg = converter.cfg
    root_p, out_p = Path(root), Path(out)
    entries = [input_entry(root_p, rel, cfg.follow_symlinks_outside) for rel in task.relpaths]
    cfg_sha = cfg.sha256()
    key = task_key(cfg_sha, [(e.relpath, e.bytes, e.sha256) for e in entries], models_sha)
    redone_because = None
    if not force:
        check = check_resume(out_p / "parts" / f"{task.name}.json", key, cfg_sha, entries,
                             out_p)
        if check.verdict is Verdict.REUSE:
            return TaskOutcome(check.part, resumed=True)
        redone_because = check.reason
    t0 = time.perf_counter()
    clips, inputs = _convert_all(converter, root_p, task.relpaths, entries)
    if folder is not None:  # a write would recreate a removed folder
        check_folder(out_p, folder)
    shard_path = out_p / f"{task.name}{FORMATS[cfg.format][0]}"
    shard = None
    if clips:
        shard = write_shard_file(shard_path, clips, cfg.format, converter.joint_set,
                                 {"config_sha256": cfg_sha, "task": task.name})
    elif shard_path.exists():
        with writing(shard_path):
            shard_path.unlink()  # an old shard of this task from an earlier run
    part = PartManifest(task.name, task.index, key, tuple(inputs), cfg_sha, shard,
                        sum(r.source_frames for r in inputs),
                        round(time.perf_counter() - t0, 3))
    if folder is not None:
        check_folder(out_p, folder)
    write_part(out_p, part)
    return TaskOutcome(part, resumed=False, redone_because=redone_because)


def _convert_all(converter: ArchiveConverter, root: Path, relpaths: Sequence[str],
                 entries: Sequence[InputRecord]
                 ) -> tuple[list[Clip | WorldClip], list[InputRecord]]:
    """The clips of every readable input and every input's record, with torch and BLAS on
    one thread (float results must not depend on how many workers share the machine)."""
    import torch
    from threadpoolctl import threadpool_limits

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    clips: list[Clip | WorldClip] = []
    inputs: list[InputRecord] = []
    try:
        with threadpool_limits(1):
            for rel, entry in zip(relpaths, entries, strict=True):
                if entry.status == "ok":
                    c, entry = converter.convert(root, rel, entry.sha256)
                    clips.extend(c)
                inputs.append(entry)
    finally:
        torch.set_num_threads(threads)
    return clips, inputs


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


def run(cfg: PipelineConfig, options: RunOptions | None = None, **settings: Any
        ) -> RunResult:
    """Run a whole pipeline: every input accounted for, shards and manifest written.

    Parameters
    ----------
    cfg : PipelineConfig
        What to make (inputs, stages, output folder or URI).
    options : RunOptions or None
        How to run it (workers, backend, resume, bar, strictness, overwrite); None: the
        defaults.
    **settings
        RunOptions fields replacing those of `options`, e.g. ``run(cfg, workers=2)``.
    """
    options = dataclasses.replace(options or RunOptions(), **settings)
    root = Path(cfg.input)
    remote = remote_filesystem(cfg.output) if is_remote(cfg.output) else None
    out = staging_folder(cfg.output) if remote else local_path(cfg.output)
    if not root.is_dir():
        raise ConfigError(f"input root {root} is not a folder; set 'input' in "
                          f"{cfg.source or 'the config'} or pass --input")
    make_output_folder(out)
    with exclusive(out) as folder:
        other = other_corpus(out, cfg.sha256())
        if other and not options.overwrite:
            raise ConfigError(f"{other}; pass --overwrite to replace it, or choose another "
                              "--output")
        if other:  # its manifest must not describe the half-new shards of this run
            (out / "manifest.json").unlink()
        return _run_locked(cfg, root, out, remote, options, folder)


def _run_locked(cfg: PipelineConfig, root: Path, out: Path, remote,
                options: RunOptions, folder: FolderIdentity) -> RunResult:
    """The run, once the output folder is locked (`folder`: its identity): plan, tasks,
    manifest (and upload)."""
    pool = executor(options, str(out), f"mocap-{cfg.sha256()[:12]}")  # its options first
    clean_temporaries(out)
    regressor = preflight(cfg)
    t0 = time.perf_counter()
    tasks = plan(cfg, root)
    if not tasks:
        raise ConfigError(f"{root}: no .npz files found under the input root")
    relpaths = [rel for t in tasks for rel in t.relpaths]
    table = load_split_table(cfg.splits, cfg.source)
    warnings = split_problems(root, relpaths, table)
    for line in warnings:
        log.warning("warning: %s", line)
    if warnings and options.strict:
        raise ConfigError(f"--strict: {warnings[0]}")
    check_split_overlap(cfg, root, relpaths, table)
    mark_in_progress(out, len(relpaths))
    remove_stale(out, {t.name for t in tasks}, FORMATS[cfg.format][0])
    bar = _progress(tasks, options.progress)
    outcomes: list[TaskOutcome] = []
    job = TaskJob(cfg, str(root), str(out), options.force,
                  models_digest(cfg.body_models) + resources_digest(cfg), folder)
    try:
        for outcome in pool.map(job, tasks):
            outcomes.append(outcome)
            _report_part(outcome, bar)
            if outcome.redone_because:
                warnings.append(f"{outcome.part.task}: redone: {outcome.redone_because}")
                log.warning("warning: %s", warnings[-1])
    except ConfigError:
        if not outcomes:  # nothing was written: the folder is as it was
            unmark(out)
        raise
    if bar is not None:
        bar.close()
    parts = sorted((o.part for o in outcomes), key=lambda p: p.index)
    manifest = build_manifest(cfg, [p.to_dict() for p in parts], load_joint_set(cfg.joint_set),
                              regressor, world_block(cfg))
    check_folder(out, folder)
    path = publish_manifest(out, manifest)
    if remote:  # shards and parts first, the manifest last
        names = [s["path"] for s in manifest["shards"]] + \
            [f"parts/{p.task}.json" for p in parts] + ["manifest.json"]
        upload(out, remote[0], remote[1], names)
        log.info("uploaded %d files to %s", len(names), cfg.output)
    return RunResult(manifest, path, time.perf_counter() - t0,
                     sum(1 for o in outcomes if o.resumed), warnings)


def _report_part(outcome: TaskOutcome, bar) -> None:
    """One finished task: a step of the bar, or a log line."""
    part = outcome.part
    if bar is not None:
        bar.update(len(part.inputs))
        return
    log.info("%s: %d inputs, %d frames, %s%s", part.task, len(part.inputs),
             part.shard.frames if part.shard else 0,
             part.shard.path if part.shard else "no shard",
             " (resumed)" if outcome.resumed else f" in {part.seconds:.1f} s")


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
