"""The corpus manifest (``manifest.json``), its JSON Schema, and corpus-level validation.

The manifest records the schema and package versions, the resolved config and its
sha256, the joint set, for a world corpus (config ``store: world``) its ``world`` block
(the frame its joints are in and the rig views are drawn from at training time), every
input file (relative path, size, sha256, status and reason, clips and frames produced),
every shard (path, format, clips, frames, bytes, sha256) and
totals per split. It holds no time stamps: reruns of the same config on the same bytes
give the same manifest.
"""

from __future__ import annotations

import hashlib
import json
from collections import Counter
from collections.abc import Callable
from importlib import resources
from pathlib import Path
from typing import Any

import jsonschema
import numpy as np

from .. import __version__
from ..cameras import Rig, load_rig
from ..config import PipelineConfig, config_digest
from ..errors import BadInput, ConfigError
from ..files import sha256_file
from ..kinds import VIEWS, WORLD, manifest_kind
from ..regressors import JointSet, joint_set_from_dict, load_joint_set, shipped_joint_sets
from ..storage import shard_files
from .bounds import DEFAULT_BOUNDS, PlausibilityBounds
from .files import one_line
from .io import check_shard_schema, read_shard_data
from .plausible import CHECK as PLAUSIBLE
from .plausible import Plausibility, corpus_plausibility
from .schema import KIND_KEY, LAYOUTS
from .validate import validate_shard

#: written in a corpus folder when a run starts, removed when its manifest is written: while
#: it is there the folder holds a run in progress or an interrupted one, and the manifest
#: (if any) may describe other shards than the ones on disk
IN_PROGRESS = "run-in-progress.json"

#: what a corpus made with the synthetic stand-ins says of itself (and readers repeat)
SYNTHETIC_NOTICE = ("built with the project's SYNTHETIC body models (not SMPL): for trying "
                    "the tool and testing, never for research results")


def synthetic_notice(folder: str | Path) -> str | None:
    """``"<folder>: built with the project's SYNTHETIC body models ..."`` when the corpus
    in `folder` says it was made with the synthetic stand-ins, else None (real body
    models, or no readable manifest: the reader's own checks report that).

    Parameters
    ----------
    folder : str or Path, the corpus folder (``manifest.json``)
    """
    try:
        manifest = json.loads((Path(folder) / "manifest.json").read_text())
    except (OSError, ValueError):
        return None
    synthetic = isinstance(manifest, dict) and manifest.get("synthetic_body_models") is True
    return f"{folder}: {SYNTHETIC_NOTICE}" if synthetic else None


def build_manifest(cfg: PipelineConfig | dict, parts: list[dict], joint_set: JointSet,
                   regressor: dict | None = None, world: dict | None = None) -> dict:
    """The manifest from part-manifests in task order; `cfg` a PipelineConfig or, for
    corpora made by other converters (target datasets), a plain dict of settings;
    `regressor` the block naming the regressor files and whether they are approximate;
    `world` the block of a world corpus (``store: world``; required for one, refused
    otherwise): the frame of its joints and the rig (spec, name, cameras) views are drawn
    from at training time. The schema version is that of the corpus kind's shards."""
    if isinstance(cfg, dict):
        config, config_sha = cfg, settings_digest(cfg)
    else:
        config, config_sha = cfg.resolved(), cfg.sha256()
    kind = manifest_kind({"config": config})
    if (kind == WORLD) != (world is not None):
        raise ValueError(f"a {kind} corpus's manifest "
                         f"{'needs' if kind == WORLD else 'takes no'} a world block")
    inputs = [i for p in parts for i in p["inputs"]]
    shards = [p["shard"] for p in parts if p["shard"]]
    synthetic = any(i.get("synthetic_model") for i in inputs)
    labels = {"synthetic_body_models": synthetic}
    if synthetic:
        labels["notice"] = SYNTHETIC_NOTICE
    return {
        "schema_version": LAYOUTS[kind].schema_version,
        "package_version": __version__,
        "config": config,
        "config_sha256": config_sha,
        **labels,
        **({"regressor": regressor} if regressor is not None else {}),
        **({"world": world} if world is not None else {}),
        "joint_set": {"name": joint_set.name, "names": list(joint_set.names),
                      "parents": list(joint_set.parents), "root": joint_set.root,
                      "flip_left": list(joint_set.flip_left),
                      "flip_right": list(joint_set.flip_right)},
        "inputs": inputs,
        "shards": shards,
        "totals": manifest_totals(inputs, shards),
    }


def settings_digest(settings: dict) -> str:
    """``config_sha256`` of a corpus made by another converter (a plain settings dict)."""
    return hashlib.sha256(json.dumps(settings, sort_keys=True).encode()).hexdigest()


def corpus_digest(manifest: dict) -> str:
    """Hex sha256 naming what a corpus holds: its shards (path and sha256, in order), its
    joint set and, for a world corpus, its ``world`` block (the rig views are drawn from).
    Equal for the same shards whatever made them or where the folder is; a changed,
    added or removed shard, or another corpus, gives another.

    Parameters
    ----------
    manifest : dict, the parsed ``manifest.json``
    """
    named = {"shards": [[s["path"], s["sha256"]] for s in manifest["shards"]],
             "joint_set": manifest["joint_set"], "world": manifest.get("world")}
    return hashlib.sha256(json.dumps(named, sort_keys=True).encode()).hexdigest()


def manifest_totals(inputs: list[dict], shards: list[dict]) -> dict:
    """The manifest's ``totals``, computed from its input records and shard entries."""
    per_split: dict[str, dict[str, int]] = {}
    for i in inputs:
        if i["status"] == "ok":
            s = per_split.setdefault(i["split"] or "train", {"inputs": 0, "clips": 0,
                                                             "frames": 0})
            s["inputs"] += 1
            s["clips"] += i["clips"]
            s["frames"] += i["frames"]
    ok = sum(1 for i in inputs if i["status"] == "ok")
    return {
        "inputs": len(inputs), "inputs_ok": ok, "inputs_skipped": len(inputs) - ok,
        "skipped_by_reason": dict(sorted(Counter(
            i["reason"] for i in inputs if i["status"] != "ok").items())),
        "clips": sum(s["clips"] for s in shards),
        "frames": sum(s["frames"] for s in shards),
        "source_frames": sum(i.get("source_frames", 0) for i in inputs),
        "bytes": sum(s["bytes"] for s in shards),
        "per_split": dict(sorted(per_split.items())),
    }


def manifest_schema() -> dict:
    """The JSON Schema (draft 2020-12) of manifest.json shipped with the package."""
    text = resources.files("mocap_pipeline").joinpath("data/manifest.schema.json").read_text()
    return json.loads(text)


def schema_errors(manifest: Any) -> list[str]:
    """Problems of a parsed manifest against the shipped JSON Schema, one line each
    (``$.path.to.key: message``), by the ``jsonschema`` package."""
    validator = jsonschema.Draft202012Validator(manifest_schema())
    errors = sorted(validator.iter_errors(manifest), key=lambda e: list(map(str, e.path)))
    return [f"${''.join(f'[{p}]' if isinstance(p, int) else f'.{p}' for p in e.path)}: "
            f"{e.message}" for e in errors]


# ------------------------------------------------- corpus validation


def unfinished_run(folder: str | Path) -> str | None:
    """A one-line warning when `folder` holds a run in progress or an interrupted one
    (``IN_PROGRESS`` is there), else None."""
    marker = Path(folder) / IN_PROGRESS
    if not marker.is_file():
        return None
    return (f"{marker}: in_progress: a run is writing this corpus or was interrupted: the "
            "manifest may not match the shards; rerun the same command (`mocap-pipeline "
            "run`, `h36m`, `3dhp-test` or `3dhp-train`) to finish it")


def validate_corpus(folder: str | Path, margin_px: float | None = None, *,
                    schema_only: bool = False, progress: bool = False,
                    inputs_root: str | Path | None = None,
                    bounds: PlausibilityBounds | None = DEFAULT_BOUNDS,
                    rig_loader: Callable[[str], Rig] = load_rig) -> list[str]:
    """Every problem of a corpus folder, one line ``<file>: <check>: <detail>`` each.

    Checks: no run is in progress; manifest.json parses and matches the JSON Schema; the
    corpus holds clips; every shard listed exists with the recorded size and sha256; each
    shard passes ``validate_shard`` (schema, metadata, finite values, frame counts, 2D
    inside the image margin, 3D/2D agreement); the shard's clips and frames match the
    manifest; no shard file is unlisted; every input's clips add up to its shard's clips.
    The manifest is not trusted for its own checks: its totals are recomputed from its
    inputs and shards, its schema version and joint set are compared with this package's
    and the shards', its config must hash to its ``config_sha256``, its input records and
    shard entries must be those of the part-manifests (``parts/``, where present), every
    clip must belong to an ok input, and the 2D margin never drops below 0 whatever the
    manifest says.
    schema_only: only the manifest, the shards' sizes, schemas and metadata (no frame data
    is read: seconds for a corpus of any size). progress: a tqdm bar over the shards.
    inputs_root: the archive the corpus was made from: every ok input's size and sha256
    are checked against its file there.
    bounds: the physical plausibility bounds every shard that passes its own checks is
    held to (``plausible.py``: bone lengths, root speed, root depth or height); None: not
    checked (``schema_only`` never checks them). rig_loader: rig spec -> Rig, for the
    rig's depth range (``cameras.load_rig`` reads the shipped rigs and rig YAML files; the
    command line passes ``convert.load_pipeline_rig``, which reads 3DHP calibrations too).
    Empty list: all checks hold.
    """
    folder = Path(folder)
    path = folder / "manifest.json"
    unfinished = unfinished_run(folder)
    if unfinished:
        return [unfinished]
    try:
        manifest = json.loads(path.read_text())
    except OSError:
        return [f"{path}: open: missing (not a corpus folder, or the run did not finish)"]
    except ValueError as exc:
        return [f"{path}: json: not valid JSON ({exc})"]
    problems = [f"{path}: schema: {e}" for e in schema_errors(manifest)]
    if problems:
        return problems
    problems += _manifest_facts(path, manifest)
    problems += _parts_lines(folder, manifest)
    if not manifest["shards"] or manifest["totals"]["clips"] == 0:
        problems.append(f"{path}: empty: empty corpus, no clip (every input was skipped: see "
                        "the manifest's `inputs` reasons)")
    if margin_px is None:  # the file under test may not loosen the check below 0
        margin_px = max(0.0, float(manifest["config"].get("placement", {})
                                   .get("margin_px", 0.0)))
    plausibility = None
    if bounds is not None and not schema_only:
        plausibility, lines = _plausibility(manifest, bounds, rig_loader)
        problems += [f"{path}: {line}" for line in lines]
    listed = set()
    clips_by_input: Counter[str] = Counter()
    shards = manifest["shards"]
    if progress:
        from tqdm import tqdm

        shards = tqdm(shards, unit="shard", desc="validate")
    for shard in shards:
        p = folder / shard["path"]
        listed.add(p.name)
        if schema_only:
            problems += _check_shard_schema(p, shard, manifest)
        else:
            problems += _check_shard(p, shard, manifest, margin_px, clips_by_input,
                                     plausibility)
    for p in shard_files(folder):  # other files (notes, folders) are the user's business
        if p.name not in listed:
            problems.append(f"{p}: unlisted: shard file not listed in the manifest")
    if schema_only:
        return problems
    ok_inputs = {i["relpath"] for i in manifest["inputs"] if i["status"] == "ok"}
    for i in manifest["inputs"]:
        if i["status"] == "ok" and clips_by_input.get(i["relpath"], 0) != i["clips"]:
            problems.append(f"{path}: inputs: input {i['relpath']!r} lists {i['clips']} "
                            f"clips, shards hold {clips_by_input.get(i['relpath'], 0)}")
    for rel, count in sorted(clips_by_input.items()):
        if rel not in ok_inputs:
            problems.append(f"{path}: inputs: shards hold {count} clip(s) of {rel!r}, which "
                            "the manifest does not list as an ok input")
    if inputs_root is not None:
        problems += _check_inputs(path, manifest, Path(inputs_root))
    return problems


def _manifest_facts(path: Path, manifest: dict) -> list[str]:
    """What the manifest says of itself that can be recomputed: schema version, totals,
    and (for a shipped joint set) the joint tree."""
    problems = []
    kind = manifest_kind(manifest)
    version = LAYOUTS[kind].schema_version
    if manifest["schema_version"] != version:
        problems.append(f"{path}: schema_version: manifest says "
                        f"{manifest['schema_version']!r}, this package writes and reads "
                        f"{version!r} for {kind} corpora")
    expected = manifest_totals(manifest["inputs"], manifest["shards"])
    for key, value in expected.items():
        if manifest["totals"].get(key, value) != value:
            problems.append(f"{path}: totals: totals.{key} is {manifest['totals'][key]!r}; "
                            f"the manifest's inputs and shards give {value!r}")
    for i in manifest["inputs"]:
        ok = i["status"] == "ok"
        if ok != (i["reason"] is None) or ok != (i["clips"] > 0):
            problems.append(f"{path}: inputs: input {i['relpath']!r} is {i['status']!r} with "
                            f"{i['clips']} clip(s) and reason {i['reason']!r}: an ok input has "
                            "clips and no reason, a skipped one a reason and no clips")
    config = manifest["config"]
    if manifest["config_sha256"] not in (config_digest(config), settings_digest(config)):
        problems.append(f"{path}: config: the config does not hash to config_sha256 (the "
                        "config or its hash was edited)")
    js = manifest["joint_set"]
    try:
        joint_set_from_dict(dict(js), f"{path}: joint_set")
        shipped = load_joint_set(js["name"]) if js["name"] in shipped_joint_sets() else None
    except ConfigError as exc:
        return problems + [f"{path}: joint_set: {one_line(exc)}"]
    if shipped is not None:
        for key in ("names", "parents", "root", "flip_left", "flip_right"):
            if js[key] != getattr(shipped, key):
                problems.append(f"{path}: joint_set: key {key!r} differs from the shipped "
                                f"joint set {shipped.name}")
    return problems


def _parts_lines(folder: Path, manifest: dict) -> list[str]:
    """A pipeline corpus's manifest is its part-manifests put together: every input record
    and shard entry must be the one its task's part recorded (parts/ absent: no check)."""
    parts_dir = folder / "parts"
    if not parts_dir.is_dir():
        return []
    parts = []
    for p in sorted(parts_dir.glob("shard-*.json")):
        try:
            parts.append(json.loads(p.read_text()))
        except (OSError, ValueError) as exc:
            return [f"{p}: json: unreadable part-manifest ({exc})"]
    parts.sort(key=lambda part: part.get("index", 0))
    path = folder / "manifest.json"
    inputs = [i for part in parts for i in part.get("inputs", [])]
    shards = [part["shard"] for part in parts if part.get("shard")]
    problems = []
    by_rel = {i.get("relpath"): i for i in inputs}
    for i in manifest["inputs"]:
        part = by_rel.get(i["relpath"])
        if part is None:
            problems.append(f"{path}: inputs: input {i['relpath']!r} is in no part-manifest")
            continue
        keys = sorted(k for k in set(i) | set(part) if i.get(k) != part.get(k))
        if keys:
            problems.append(f"{path}: inputs: input {i['relpath']!r} differs from its "
                            f"part-manifest in {', '.join(keys)}")
    if len(inputs) != len(manifest["inputs"]):
        problems.append(f"{path}: inputs: {len(manifest['inputs'])} inputs, the "
                        f"part-manifests record {len(inputs)}")
    if shards != manifest["shards"]:
        problems.append(f"{path}: shards: the shard entries differ from the part-manifests'")
    return problems


def _check_inputs(path: Path, manifest: dict, root: Path) -> list[str]:
    """Every ok input's size and sha256 against its file under the archive `root`."""
    problems = []
    for i in manifest["inputs"]:
        if i["status"] != "ok":
            continue
        file = root / i["relpath"]
        if not file.is_file():
            problems.append(f"{path}: inputs: {i['relpath']!r} is not in {root}")
        elif file.stat().st_size != i["bytes"] or sha256_file(file) != i["sha256"]:
            problems.append(f"{path}: inputs: {i['relpath']!r} differs from {file} (size or "
                            "sha256): the archive changed, or the manifest was edited")
    return problems


def _check_shard_schema(p: Path, shard: dict, manifest: dict) -> list[str]:
    """Size, schema, metadata and joint set of one listed shard, without its data."""
    if not p.is_file():
        return [f"{p}: open: listed in the manifest but missing"]
    problems = []
    if p.stat().st_size != shard["bytes"]:
        problems.append(f"{p}: size: {p.stat().st_size} bytes, manifest says {shard['bytes']}")
    try:
        meta = check_shard_schema(p)
    except BadInput as exc:
        return problems + [one_line(exc)]
    problems += _kind_lines(p, meta, manifest)
    if meta.get("joint_set") != manifest["joint_set"]["name"]:
        problems.append(f"{p}: joint_set: joint set {meta.get('joint_set')!r}, manifest says "
                        f"{manifest['joint_set']['name']!r}")
    return problems


def _kind_lines(p: Path, meta: dict, manifest: dict) -> list[str]:
    """A shard of another corpus kind than the manifest's (e.g. a view shard copied into a
    world corpus): one ``kind`` line."""
    kind, wanted = meta.get(KIND_KEY, VIEWS), manifest_kind(manifest)
    if kind == wanted:
        return []
    return [f"{p}: kind: a {kind} shard in a {wanted} corpus (the manifest's config says "
            f"store: {wanted}); rerun the `mocap-pipeline run` that made the corpus"]


def _count_clips(p: Path, clips_by_input: Counter) -> None:
    """Count the clips of a shard that failed ``validate_shard`` by input, when its
    relpath column still reads: one bad clip is then one problem, not also a count
    mismatch for every input of its shard."""
    try:
        relpaths = read_shard_data(p, only=["relpath"]).columns["relpath"]
    except Exception:  # any reader failure: the shard's own problem is reported already
        return
    clips_by_input.update(str(r) for r in relpaths)


def _plausibility(manifest: dict, bounds: PlausibilityBounds,
                  rig_loader: Callable[[str], Rig]) -> tuple[Plausibility | None, list[str]]:
    """The plausibility checks' context of a corpus (None when its joint set is unsound:
    ``_manifest_facts`` says so) and a line when its rig does not load."""
    try:
        joint_set = joint_set_from_dict(dict(manifest["joint_set"]), "joint_set")
    except ConfigError:
        return None, []
    return corpus_plausibility(manifest, joint_set, bounds, rig_loader,
                               world=manifest_kind(manifest) == WORLD)


def _check_shard(p: Path, shard: dict, manifest: dict, margin_px: float,
                 clips_by_input: Counter, plausibility: Plausibility | None) -> list[str]:
    if not p.is_file():
        return [f"{p}: open: listed in the manifest but missing"]
    problems = []
    size = p.stat().st_size
    if size != shard["bytes"]:
        problems.append(f"{p}: size: {size} bytes, manifest says {shard['bytes']}")
    if sha256_file(p) != shard["sha256"]:
        problems.append(f"{p}: sha256: differs from the manifest (file changed or corrupt)")
    found = validate_shard(p, margin_px=margin_px, plausibility=plausibility)
    problems += found
    if any(not line.startswith(f"{p}: {PLAUSIBLE}: ") for line in found):
        _count_clips(p, clips_by_input)
        return problems
    # validate_shard has checked the frames; the counts need only two small columns
    data = read_shard_data(p, only=["relpath", "num_frames", "fps"])
    problems += _kind_lines(p, data.meta, manifest)
    relpaths, frames = data.columns["relpath"], int(data.columns["num_frames"].sum())
    if len(relpaths) != shard["clips"] or frames != shard["frames"]:
        problems.append(f"{p}: counts: holds {len(relpaths)} clips / {frames} frames, "
                        f"manifest says {shard['clips']} / {shard['frames']}")
    if data.meta.get("joint_set") != manifest["joint_set"]["name"] or \
            list(data.meta.get("joint_names", [])) != list(manifest["joint_set"]["names"]):
        problems.append(f"{p}: joint_set: joint set {data.meta.get('joint_set')!r} "
                        f"({len(data.meta.get('joint_names', []))} names), manifest says "
                        f"{manifest['joint_set']['name']!r}")
    fps = manifest["config"].get("fps")
    if isinstance(fps, (int, float)) and len(relpaths):
        # a corpus may keep some inputs at their own rate (the 3DHP test set's 50 Hz ones)
        by_relpath = manifest["config"].get("fps_by_relpath") or {}
        if not isinstance(by_relpath, dict) or not all(
                isinstance(v, (int, float)) for v in by_relpath.values()):
            by_relpath = {}  # malformed: every clip is held to the config's fps
        wanted = np.array([by_relpath.get(str(r), fps) for r in relpaths], dtype=np.float64)
        if not np.allclose(data.columns["fps"], wanted, rtol=0, atol=1e-6):
            problems.append(f"{p}: fps: clips are at {sorted(set(data.columns['fps']))} Hz, "
                            f"the manifest's config says {fps} Hz"
                            + (f" ({by_relpath} by input)" if by_relpath else ""))
    clips_by_input.update(str(r) for r in relpaths)
    return problems
