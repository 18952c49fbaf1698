"""Corpus kinds and the Converter protocol their conversions follow.

A converter turns one input into the clips a corpus stores of it and the input's
manifest record; a corpus is the clips of its inputs in shards, the records in its
manifest. The runner drives an ``ArchiveConverter`` over an AMASS archive (a task's
inputs one by one, resumable per task); each target dataset (``targets``) is a
``DatasetConverter`` that lists its own inputs (files or sequences). A new kind of
corpus made from an archive is a new ArchiveConverter and a rule in ``corpus_kind``: the
plan, resume, backends, shards and manifest stay as they are.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Protocol

from .config import PipelineConfig

if TYPE_CHECKING:
    from .records import Clip, InputRecord
    from .regressors import JointSet

#: clips placed in views of a camera rig, ``views_per_sequence`` views of every clip
VIEWS = "views"
#: every resampled sequence once and whole, in the source's world frame (z-up metres, no
#: placement, no view): views are drawn from the config's rig at training time
WORLD = "world"
#: every corpus kind (the config key ``store`` names one)
KINDS = (VIEWS, WORLD)


def corpus_kind(cfg: PipelineConfig) -> str:
    """The kind of corpus `cfg` makes (the key of ``convert.CONVERTERS``): its ``store``.

    Parameters
    ----------
    cfg : PipelineConfig, a resolved pipeline config
    """
    return cfg.store


def manifest_kind(manifest: dict) -> str:
    """The kind of corpus a parsed ``manifest.json`` describes: its config's ``store``;
    absent (every view corpus, and corpora of target datasets) means ``views``.

    Parameters
    ----------
    manifest : dict, the parsed manifest (any dict: a damaged one gives ``views``)
    """
    config = manifest.get("config") if isinstance(manifest, dict) else None
    store = config.get("store", VIEWS) if isinstance(config, dict) else VIEWS
    return store if store in KINDS else VIEWS


class Converter(Protocol):
    """One input -> the clips a corpus stores of it and the input's record.

    ``convert`` accounts for every input: an input it cannot use gives no clip and a
    record with status ``skipped`` and a one-line reason; it raises (BadInput,
    ConfigError) only where its kind refuses the whole corpus for the problem (e.g.
    Human3.6M 2D detections that lack a sequence)."""

    @property
    def joint_set(self) -> JointSet:
        """The joint set of every clip."""
        ...

    def convert(self, root: Path, relpath: str, sha256: str | None = None
                ) -> tuple[list[Clip], InputRecord]:
        """The clips of input `relpath` under `root` and its record.

        Parameters
        ----------
        root : Path
            The folder (or file) the inputs are named relative to.
        relpath : str
            The input's name (POSIX separators), as the record and the clips carry it.
        sha256 : str or None
            The input's hash when the caller has it already.
        """
        ...


class ArchiveConverter(Converter, Protocol):
    """A converter the runner drives over an archive under one PipelineConfig."""

    cfg: PipelineConfig

    def planned_frames(self, source_frames: int, source_fps: float) -> int:
        """Frames the corpus will store of an input of `source_frames` at `source_fps` Hz
        (read from its header: the planner groups tasks of about ``shard_frames``)."""
        ...


class DatasetConverter(Converter, Protocol):
    """A converter of a fixed dataset (``targets``): it lists its own inputs."""

    def inputs(self) -> list[str]:
        """The names of every input, in corpus order (BadInput when there is none)."""
        ...
