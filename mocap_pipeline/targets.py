"""Corpora of the target datasets (Human3.6M, MPI-INF-3DHP) in the same shards, manifest
and checks as the AMASS corpora, so the loader and the training code read them alike.

Each dataset is a converter (``kinds.DatasetConverter``: one input -> its clips and
record) that lists its own inputs: a (subject, action) of the prepared Human3.6M file,
a test-set or a training-set sequence of MPI-INF-3DHP. ``_write_corpus`` converts every
input, then writes the shards and the manifest as the runner does (``corpus_folder``:
under the folder's lock, marked in progress until the manifest is written last). There
is no per-task resume: a whole conversion takes well under a minute at the real
datasets' size (README: Performance), most of it reading the files every input needs,
and its shards carry no task key.
"""

from __future__ import annotations

from pathlib import Path

from .corpus_folder import mark_in_progress, publish_manifest, write_shard_file
from .errors import BadInput, input_reason
from .files import sha256_file
from .kinds import DatasetConverter
from .records import Clip, InputRecord
from .regressors import JointSet, load_joint_set
from .shards import FORMATS, build_manifest
from .sources.amass import ReadLimits
from .sources.h36m import (
    array_digest,
    h36m_sequence_clips,
    load_positions_2d,
    load_positions_3d,
    subject_cameras,
)
from .storage import clean_temporaries, exclusive, make_output_folder


class H36mSequences:
    """The prepared Human3.6M files: one input per (subject, action) of the 3D file, named
    ``<3D file name>#<subject>/<action>`` (relative to the file's folder); its record has
    the sha256 of its 3D array. 2D from `data_2d` (detections) or else projected."""

    def __init__(self, data_3d: str | Path, data_2d: str | Path | None = None,
                 limits: ReadLimits = ReadLimits()) -> None:
        from .cameras import load_rig

        self.positions_3d = load_positions_3d(data_3d, limits)
        self.positions_2d = load_positions_2d(data_2d, limits) if data_2d is not None else None
        self.name = Path(data_3d).name
        self.rig = load_rig("h36m")
        self.joint_set = load_joint_set("h36m17")

    def inputs(self) -> list[str]:
        """Subjects sorted, then actions sorted (BadInput: a subject the rig lacks)."""
        names = []
        for subject in sorted(self.positions_3d):
            subject_cameras(self.rig, subject)
            names += [f"{self.name}#{subject}/{a}" for a in sorted(self.positions_3d[subject])]
        return names

    def convert(self, root: Path, relpath: str, sha256: str | None = None
                ) -> tuple[list[Clip], InputRecord]:
        subject, action = relpath.split("#", 1)[1].split("/", 1)
        clips = h36m_sequence_clips(self.positions_3d, self.positions_2d, subject, action,
                                    subject_cameras(self.rig, subject), self.name)
        world = self.positions_3d[subject][action]
        return clips, _record(relpath, world.nbytes, array_digest(world), len(world), clips)


class MpiInf3dhpTestSequences:
    """The MPI-INF-3DHP test set: one input per ``TS*/annot_data.mat`` under `root`, its
    valid runs as clips at the sequence's own rate; 3D from `annot3`."""

    def __init__(self, root: str | Path, annot3: str = "annot3") -> None:
        self.root, self.annot3 = Path(root), annot3
        self.joint_set = load_joint_set("mpi_inf_3dhp17")

    def inputs(self) -> list[str]:
        from .sources.mpi_inf_3dhp import sequences_of_test_set

        return [f"{s}/annot_data.mat" for s in sequences_of_test_set(self.root)]

    def convert(self, root: Path, relpath: str, sha256: str | None = None
                ) -> tuple[list[Clip], InputRecord]:
        from .sources.mpi_inf_3dhp import clips_of_test_sequence

        clips, frames = clips_of_test_sequence(root, relpath.split("/")[0], annot3=self.annot3)
        path = Path(root) / relpath
        return clips, _record(relpath, path.stat().st_size, sha256 or sha256_file(path),
                              frames, clips, why_none="its valid_frame marks no frame valid")


class MpiInf3dhpTrainingSequences:
    """The MPI-INF-3DHP training set: one input per ``S*/Seq*/annot.mat`` under `root`,
    the valid frames of `cameras` resampled to `fps` Hz; a sequence that cannot be read
    is skipped with its reason."""

    def __init__(self, root: str | Path, cameras: tuple[int, ...], annot3: str,
                 fps: float) -> None:
        self.root, self.cameras, self.annot3, self.fps = Path(root), cameras, annot3, fps
        self.joint_set = load_joint_set("mpi_inf_3dhp17")

    def inputs(self) -> list[str]:
        from .sources.mpi_inf_3dhp import find_sequences

        return [f"{s}/{q}/annot.mat" for s, q in find_sequences(self.root)]

    def convert(self, root: Path, relpath: str, sha256: str | None = None
                ) -> tuple[list[Clip], InputRecord]:
        from .sources.mpi_inf_3dhp import SEQUENCE_INFO, training_sequence_clips

        subject, sequence = relpath.split("/")[:2]
        path = Path(root) / relpath
        sha = sha256 or sha256_file(path)
        try:
            clips = training_sequence_clips(root, subject, sequence, self.cameras,
                                            self.annot3, self.fps)
        except BadInput as exc:
            return [], InputRecord(relpath, path.stat().st_size, sha, status="skipped",
                                   reason=input_reason(str(exc), str(path)), split="train")
        frames, source_fps = SEQUENCE_INFO[(subject, sequence)]
        return clips, _record(relpath, path.stat().st_size, sha, frames, clips, source_fps)


def write_h36m_corpus(data_3d: str | Path, out: str | Path, data_2d: str | Path | None = None,
                      fmt: str = "parquet", clips_per_shard: int = 64, *,
                      limits: ReadLimits = ReadLimits()) -> dict:
    """Convert the prepared Human3.6M files into a corpus folder; returns the manifest.

    Every (subject, action) is one input record (sha256 of its 3D array), split by subject
    (S9, S11 test). With `data_2d` the shards hold detector 2D (marked
    ``joints_2d: detected`` in their metadata, so validation skips the reprojection
    check); without it, the projections of the 3D joints.

    Parameters
    ----------
    data_3d : str or Path
        ``data_3d_h36m.npz`` (``positions_3d``: {subject: {action: (T, 32, 3) metres}}).
    out : str or Path
        The corpus folder (created).
    data_2d : str or Path or None
        2D detections ({subject: {action: [4 x (T', 17, 2) pixels]}}), or None.
    fmt : str
        Shard format, ``"parquet"`` or ``"hdf5"``.
    clips_per_shard : int
        About this many clips per shard (a sequence's clips stay in one shard).
    limits : ReadLimits
        Decompressed bytes per file member and frames per sequence, refused before
        reading (``max_array_bytes``, ``max_frames``).
    """
    converter = H36mSequences(data_3d, data_2d, limits)
    extra = {"source": "h36m", "joints_2d": "detected" if data_2d is not None else "projected"}
    config = {"source": "h36m", "data_3d": converter.name,
              "data_2d": None if data_2d is None else Path(data_2d).name, "format": fmt,
              "fps": 50.0, "placement": {"margin_px": 0.0}, "clips_per_shard": clips_per_shard}
    return _write_corpus(converter, Path(data_3d).parent, out, fmt, clips_per_shard, extra,
                         config)


def write_3dhp_test_corpus(root: str | Path, out: str | Path, fmt: str = "parquet",
                           annot3: str = "annot3", clips_per_shard: int = 64) -> dict:
    """Convert the MPI-INF-3DHP test set (``<root>/TS*/annot_data.mat``) into a corpus of
    valid-frame clips (2D marked ``annotated``), each at its sequence's full rate
    (TS1-TS4 25 Hz, TS5-TS6 50 Hz: ``fps_by_relpath``; the model sees 25 Hz, ``fps``);
    3D from `annot3` (``annot3`` or ``univ_annot3``, recorded). Returns the manifest.

    Parameters
    ----------
    root : str or Path
        The folder holding ``TS1`` ... ``TS6``.
    out : str or Path
        The corpus folder (created).
    fmt : str
        Shard format, ``"parquet"`` or ``"hdf5"``.
    annot3 : str
        ``"annot3"`` (camera-frame mm) or ``"univ_annot3"`` (universal skeleton).
    clips_per_shard : int
        About this many clips per shard (a sequence's clips stay in one shard).
    """
    from .sources.mpi_inf_3dhp import MODEL_FPS, SEQUENCE_FPS

    config = {"source": "mpi_inf_3dhp_test", "root": Path(root).name, "format": fmt,
              "fps": MODEL_FPS, "annot3": annot3,
              "fps_by_relpath": {f"{s}/annot_data.mat": f for s, f in SEQUENCE_FPS.items()
                                 if f != MODEL_FPS},
              "placement": {"margin_px": 0.0}, "clips_per_shard": clips_per_shard}
    return _write_corpus(MpiInf3dhpTestSequences(root, annot3), Path(root), out, fmt,
                         clips_per_shard, {"source": "mpi_inf_3dhp_test",
                                           "joints_2d": "annotated", "joints_3d": annot3},
                         config)


def write_3dhp_train_corpus(root: str | Path, out: str | Path, fmt: str = "parquet",
                            cameras: tuple[int, ...] | None = None, annot3: str = "annot3",
                            fps: float = 25.0, clips_per_shard: int = 64) -> dict:
    """Convert the MPI-INF-3DHP training set (``<root>/S*/Seq*/annot.mat`` and
    ``camera.calibration``) into a corpus (split ``train``, 2D ``annotated``): valid
    frames of `cameras` (default the common 8), resampled to `fps`. A sequence that
    cannot be read is skipped with its reason. Returns the manifest.

    Parameters
    ----------
    root : str or Path
        The folder holding ``S1`` ... ``S8``.
    out : str or Path
        The corpus folder (created).
    fmt : str
        Shard format, ``"parquet"`` or ``"hdf5"``.
    cameras : tuple of int or None
        Camera indices 0..13; None: ``TRAINING_CAMERAS``.
    annot3 : str
        ``"annot3"`` (camera-frame mm) or ``"univ_annot3"`` (universal skeleton).
    fps : float
        Output rate, Hz (sampled down from 25 or 50 Hz, never up).
    clips_per_shard : int
        About this many clips per shard (a sequence's clips stay in one shard).
    """
    from .sources.mpi_inf_3dhp import TRAINING_CAMERAS, require_scipy

    require_scipy()
    cameras = tuple(TRAINING_CAMERAS if cameras is None else cameras)
    config = {"source": "mpi_inf_3dhp_train", "root": Path(root).name, "format": fmt,
              "fps": float(fps), "cameras": list(cameras), "annot3": annot3,
              "placement": {"margin_px": 0.0}, "clips_per_shard": clips_per_shard}
    return _write_corpus(MpiInf3dhpTrainingSequences(root, cameras, annot3, fps), Path(root),
                         out, fmt, clips_per_shard,
                         {"source": "mpi_inf_3dhp_train", "joints_2d": "annotated",
                          "joints_3d": annot3}, config)


def _write_corpus(converter: DatasetConverter, root: Path, out: str | Path, fmt: str,
                  clips_per_shard: int, extra: dict, config: dict) -> dict:
    """Every input of `converter` converted (all before any file is written: a dataset
    the converter refuses leaves the folder as it was), then the shards of the inputs
    with clips (sequences kept whole), the manifest last; the skipped inputs' records
    come after the others. Returns the manifest."""
    out = Path(out)
    make_output_folder(out)
    with exclusive(out):
        converted = [converter.convert(root, rel) for rel in converter.inputs()]
        used = [(clips, rec) for clips, rec in converted if clips]
        skipped = [rec.to_dict() for _, rec in converted if rec.status != "ok"]
        clean_temporaries(out)
        mark_in_progress(out, len(converted))
        parts = [_shard_part(out, n, group, fmt, converter.joint_set, extra)
                 for n, group in enumerate(_pack(used, clips_per_shard))]
        if skipped:
            parts.append({"inputs": skipped, "shard": None})
        manifest = build_manifest(config, parts, converter.joint_set)
        publish_manifest(out, manifest)
    return manifest


def _shard_part(out: Path, n: int, group: list[tuple[list[Clip], InputRecord]], fmt: str,
                joint_set: JointSet, extra: dict) -> dict:
    """Shard `n` of the inputs in `group` and its part: their records and its entry."""
    path = out / f"shard-{n:05d}{FORMATS[fmt][0]}"
    entry = write_shard_file(path, [c for clips, _ in group for c in clips], fmt, joint_set,
                             extra)
    return {"inputs": [rec.to_dict() for _, rec in group], "shard": entry.to_dict()}


def _pack(inputs: list[tuple[list[Clip], InputRecord]], per_shard: int
          ) -> list[list[tuple[list[Clip], InputRecord]]]:
    """Consecutive groups of inputs, each closed once it holds `per_shard` clips or more."""
    groups, current, count = [], [], 0
    for item in inputs:
        if current and count >= per_shard:
            groups.append(current)
            current, count = [], 0
        current.append(item)
        count += len(item[0])
    return groups + ([current] if current else [])


def _record(relpath: str, size: int, sha256: str, source_frames: int, clips: list[Clip],
            source_fps: float | None = None, *, why_none: str = "") -> InputRecord:
    """An input's record: its size, hash and source frames, its clips and their frames;
    the source rate defaults to its clips' (the split is theirs too). An input without a
    clip is a skipped one, its reason `why_none` (what the input lacks), so that every
    input of the dataset is accounted for in the manifest."""
    first = clips[0] if clips else None
    rate = source_fps if source_fps is not None else first.fps if first else None
    record = InputRecord(relpath, int(size), sha256, source_frames=int(source_frames),
                         source_fps=None if rate is None else float(rate),
                         split=first.split if first else None, clips=len(clips),
                         frames=sum(c.num_frames for c in clips))
    if not clips:
        record.status = "skipped"
        record.reason = f"no clip of its {int(source_frames)} frames: " + (
            why_none or "nothing in it can be stored")
    return record
