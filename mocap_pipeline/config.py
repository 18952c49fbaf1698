"""Typed pipeline configuration read from YAML. Unknown keys and wrong types are errors.

Relative paths in a config file are resolved against the file's folder. Values of the
form ``${ENV_VAR}`` are replaced by the environment variable (error if unset), so real
data paths can come from the environment.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import re
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .errors import ConfigError
from .sources.splits import load_split_table
from .strict_yaml import check_keys, read_mapping

DATA_DIR = Path(__file__).parent / "data"


@dataclass
class PlacementConfig:
    """Where subjects stand in the virtual views (see placement.py)."""

    margin_px: float = 10.0       # pixels every joint keeps from the image border
    near_m: float = 0.5           # minimum depth of every joint in the camera frame
    max_retries: int = 32         # attempts per view (camera, yaw, floor points)
    min_clip_frames: int = 81     # shortest clip a split may make
    root_slack_m: float = 1.0     # how far the root may leave the rig's floor region
    clip_frames: int = 0          # > 0: cut sequences into clips of at most this many frames
    # "region": the root stays in the rig's floor region (+ root_slack_m); "view": it may
    # leave it while every joint stays in the image and the root's depth in the range below
    method: str = "region"
    min_root_depth_m: float = 3.0  # view: nearest root depth (camera z), metres
    max_root_depth_m: float = 10.0  # view: farthest root depth, metres


@dataclass
class PipelineConfig:
    """One pipeline run: inputs, stages and outputs."""

    input: str = ""
    body_models: str = ""
    output: str = "corpus"
    model_type: str = ""  # "" = per file; set to refuse other model types
    dmpls: bool = True
    regressor: str = "h36m17"
    allow_approximate_regressor: bool = False  # approximate regressor with real models
    joint_set: str = "h36m17"
    fps: float = 50.0
    allow_upsample: bool = False
    fps_overrides: dict[str, float] = field(default_factory=dict)
    splits: str | dict[str, Any] = "amass"
    rig: str = "h36m"
    views_per_sequence: int = 4
    placement: PlacementConfig = field(default_factory=PlacementConfig)
    keep_world: bool = False
    # "views": every clip stored as placed views (the corpus kind ``kinds.VIEWS``);
    # "world": every resampled sequence once, whole, unplaced (``kinds.WORLD``): the views
    # are drawn from ``rig`` at training time
    store: str = "views"
    format: str = "parquet"
    shard_frames: int = 500_000
    shard_order: str = "sorted"  # "mixed": inputs spread over the shards by a seeded order
    seed: int = 0
    dtype: str = "float32"
    follow_symlinks_outside: bool = False  # read archive symlinks leading outside `input`
    max_frames: int = 1_000_000     # frames per input array (refused before reading)
    max_array_mb: float = 1024.0    # decompressed MiB per input array (refused before reading)
    max_translation_m: float = 1000.0  # how far an input's `trans` may reach from the origin
    max_skipped_fraction: float = 0.5  # a run skipping more of its inputs fails (exit 1)
    source: str = ""  # path of the YAML this came from (set by the loader)

    def resolved(self) -> dict[str, Any]:
        """Plain dict of every setting (the source path left out), for the manifest.
        ``store`` is left out at its default, ``views``: view corpora keep the manifest
        (and config hash) they had before the key existed; readers take its absence for
        ``views`` (``kinds.manifest_kind``)."""
        d = dataclasses.asdict(self)
        d.pop("source")
        if d["store"] == "views":
            del d["store"]
        return d

    def sha256(self) -> str:
        """Hash of every setting that shapes the output. Locations (input, output,
        body_models) are left out: the runner hashes the bytes found there instead."""
        return config_digest(self.resolved())


def config_digest(settings: dict[str, Any]) -> str:
    """sha256 of a resolved pipeline config (``PipelineConfig.resolved()``, as a manifest
    stores it) without its locations and run checks: what ``config_sha256`` records."""
    content = {k: v for k, v in settings.items() if k not in _PATH_KEYS + _RUN_CHECK_KEYS}
    if content.get("shard_order") == "sorted":  # the order before the key existed: corpora
        del content["shard_order"]              # made then keep their config hash
    blob = json.dumps(content, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()


_CHOICES = {
    "format": ("parquet", "hdf5"),
    "model_type": ("", "smpl", "smplh", "smplx"),
    "dtype": ("float32", "float64"),
    "shard_order": ("sorted", "mixed"),
    "store": ("views", "world"),
}
_PATH_KEYS = ("input", "body_models", "output")
#: settings that judge a run but never change its output (left out of the hash)
_RUN_CHECK_KEYS = ("max_skipped_fraction", "allow_approximate_regressor")
#: keys naming a shipped resource or a file; file-like values resolve like paths
_RESOURCE_KEYS = ("regressor", "rig", "joint_set", "splits")
_FILE_SUFFIXES = (".yaml", ".yml", ".npz", ".npy")
_ENV = re.compile(r"\$\{([A-Za-z_][A-Za-z0-9_]*)\}")


def load_config(path: str | Path, **overrides: Any) -> PipelineConfig:
    """Read a pipeline YAML; `overrides` (e.g. from the command line) replace its values."""
    path = Path(path)
    raw = read_mapping(path, empty_ok=True)
    overrides = {k: v for k, v in overrides.items() if v is not None}
    raw.update(overrides)
    cfg = _build(PipelineConfig, _expand_env(raw, path), str(path), "")
    cfg.source = str(path.resolve())
    for key in _PATH_KEYS:
        value = getattr(cfg, key)
        if value and "://" not in value:  # config paths: from the file; command line: cwd
            base = Path.cwd() if key in overrides else path.parent
            setattr(cfg, key, str((base / value).resolve()))
    for key in _RESOURCE_KEYS:
        value = getattr(cfg, key)
        if isinstance(value, str) and ("/" in value or value.endswith(_FILE_SUFFIXES)):
            base = Path.cwd() if key in overrides else path.parent
            setattr(cfg, key, str((base / value).resolve()))
    _check(cfg, path)
    return cfg


#: the command-line option that replaces a config key, for the unset-variable message
_OPTIONS = {"input": "--input", "output": "--output", "body_models": "--body-models",
            "regressor": "--regressor"}


def _expand_env(value: Any, path: Path, key: str = "") -> Any:
    """Replace ``${VAR}`` in every string of a parsed config; `key` names where we are."""
    if isinstance(value, dict):
        return {k: _expand_env(v, path, f"{key}.{k}" if key else str(k))
                for k, v in value.items()}
    if isinstance(value, list):
        return [_expand_env(v, path, key) for v in value]
    if isinstance(value, str):
        def sub(m: re.Match) -> str:
            if m.group(1) not in os.environ:
                option = _OPTIONS.get(key)
                raise ConfigError(
                    f"{path}: key '{key}': environment variable {m.group(1)} is not set; "
                    f"set it (export {m.group(1)}=...)"
                    + (f" or pass {option} on the command line" if option else ""))
            return os.environ[m.group(1)]
        return _ENV.sub(sub, value)
    return value


def _build(cls: type, raw: Any, source: str, prefix: str) -> Any:
    if not isinstance(raw, dict):
        raise ConfigError(f"{source}: '{prefix.rstrip('.')}' must be a mapping")
    hints = typing.get_type_hints(cls)
    names = sorted(f.name for f in dataclasses.fields(cls) if f.name != "source")
    check_keys(raw, names, source, prefix)
    kwargs = {k: _coerce(hints[k], v, source, prefix + k) for k, v in raw.items()}
    return cls(**kwargs)


def _coerce(hint: Any, value: Any, source: str, key: str) -> Any:
    if dataclasses.is_dataclass(hint):
        return _build(hint, value, source, key + ".")
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        for option in typing.get_args(hint):
            try:
                return _coerce(option, value, source, key)
            except ConfigError:
                continue
        raise _type_error(source, key, hint, value)
    if origin is dict:
        kt, vt = typing.get_args(hint)
        if not isinstance(value, dict):
            raise _type_error(source, key, hint, value)
        return {_coerce(kt, k, source, f"{key}.{k}"): _coerce(vt, v, source, f"{key}.{k}")
                for k, v in value.items()}
    if hint is Any:
        return value
    if hint is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if hint in (int, float, str, bool) and type(value) is hint:
        return value
    raise _type_error(source, key, hint, value)


def _type_error(source: str, key: str, hint: Any, value: Any) -> ConfigError:
    name = getattr(hint, "__name__", str(hint))
    return ConfigError(f"{source}: key '{key}' must be {name}, got {type(value).__name__} "
                       f"{value!r}")


#: the most views one sequence may ask for (the largest rig has 28 cameras)
MAX_VIEWS_PER_SEQUENCE = 64


def _ranges(cfg: PipelineConfig) -> list[tuple[str, float, float, float, bool]]:
    """(key, value, low, high, low inclusive) of every numeric setting."""
    pc, inf = cfg.placement, math.inf
    out = [("fps", cfg.fps, 0, 10_000, False),
           ("views_per_sequence", cfg.views_per_sequence, 1, MAX_VIEWS_PER_SEQUENCE, True),
           ("shard_frames", cfg.shard_frames, 1, inf, True),
           ("seed", cfg.seed, 0, 2**63 - 1, True),
           ("max_skipped_fraction", cfg.max_skipped_fraction, 0, 1, True),
           ("max_frames", cfg.max_frames, 1, inf, True),
           ("max_array_mb", cfg.max_array_mb, 0, inf, False),
           ("max_translation_m", cfg.max_translation_m, 0, inf, False),
           ("placement.margin_px", pc.margin_px, 0, 10_000, True),
           ("placement.near_m", pc.near_m, 0, 1_000, False),
           ("placement.max_retries", pc.max_retries, 1, 100_000, True),
           ("placement.min_clip_frames", pc.min_clip_frames, 1, inf, True),
           ("placement.root_slack_m", pc.root_slack_m, 0, 1_000, True),
           ("placement.clip_frames", pc.clip_frames, 0, inf, True),
           ("placement.min_root_depth_m", pc.min_root_depth_m, 0, 1_000, False),
           ("placement.max_root_depth_m", pc.max_root_depth_m, 0, 1_000, False)]
    out += [(f"fps_overrides.{k}", v, 0, 10_000, False) for k, v in cfg.fps_overrides.items()]
    return out


def _check(cfg: PipelineConfig, path: Path) -> None:
    for key, allowed in _CHOICES.items():
        if getattr(cfg, key) not in allowed:
            raise ConfigError(f"{path}: key '{key}' is {getattr(cfg, key)!r}; expected one of "
                              + ", ".join(repr(a) for a in allowed))
    for key, value, low, high, inclusive in _ranges(cfg):
        above = value >= low if inclusive else value > low
        if not (math.isfinite(value) and above and value <= high):
            bounds = f"{'[' if inclusive else '('}{low:g}, {high:g}]"
            raise ConfigError(f"{path}: key '{key}' = {value!r} must be a finite number in "
                              f"{bounds}")
    _check_placement(cfg.placement, path)
    _check_output_outside_input(cfg, path)
    load_split_table(cfg.splits, cfg.source)  # fail early on a bad split table


#: placement.method values (see placement.py)
PLACEMENT_METHODS = ("region", "view")


def _check_placement(pc: PlacementConfig, path: Path) -> None:
    if pc.method not in PLACEMENT_METHODS:
        raise ConfigError(f"{path}: key 'placement.method' is {pc.method!r}; expected one of "
                          + ", ".join(repr(m) for m in PLACEMENT_METHODS))
    if pc.min_root_depth_m >= pc.max_root_depth_m:
        raise ConfigError(f"{path}: key 'placement.min_root_depth_m' ({pc.min_root_depth_m}) "
                          f"must be below 'placement.max_root_depth_m' "
                          f"({pc.max_root_depth_m}); raise the maximum or lower the minimum")


def _check_output_outside_input(cfg: PipelineConfig, path: Path) -> None:
    """The corpus must not be written into the archive it is made from (the walker would
    find it, and a rerun would read its own output)."""
    if not cfg.input or not cfg.output or "://" in cfg.output:
        return
    source, out = Path(cfg.input).resolve(), Path(cfg.output).resolve()
    if out == source or source in out.parents:
        raise ConfigError(f"{path}: key 'output' ({out}) is the input archive or inside it "
                          f"({source}); write the corpus somewhere else")
