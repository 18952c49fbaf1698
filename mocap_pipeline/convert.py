"""One input file to clips: read -> resample -> joints -> (placement -> projection).

The stages are plain functions on records; this module strings them together for one
AMASS file and accounts for it (processed, or skipped with a one-line reason). Where it
runs (this process, a joblib worker, a Dask worker) is the runner's business.
``converter_for(cfg)`` picks the converter of the config's corpus kind (``kinds``):
``ViewConverter`` (placed and projected views) or ``WorldConverter`` (the whole sequence's
world joints, once). Both share reading, resampling and the joints (``ArchiveStages``).
"""

from __future__ import annotations

import hashlib
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO

import numpy as np
import torch

from .body import find_dmpl_file, find_model_file, load_body_model
from .body.joints import JointRegressor
from .cameras import Rig, load_rig
from .config import PipelineConfig
from .errors import BadInput, PipelineError, input_reason
from .kinds import VIEWS, WORLD, ArchiveConverter, corpus_kind
from .placement import Placement, Projection, apply_placement, place_sequence
from .records import Clip, InputRecord, Motion, WorldClip
from .regressors import JointSet, load_joint_set, load_regressor
from .resample import apply_fps_override, resample
from .sources.amass import InputChanged, ReadLimits, open_input, read_motion
from .sources.mpi_inf_3dhp import training_rig
from .sources.splits import SKIP, assign_split, load_split_table, skip_reason


def load_pipeline_rig(spec: str) -> Rig:
    """The rig a config's ``rig`` names: a shipped rig, a rig YAML, or an MPI-INF-3DHP
    ``camera.calibration`` file (the dataset's own format, read by its source)."""
    if spec.endswith(".calibration"):
        return training_rig(spec, name=Path(spec).stem)
    return load_rig(spec)


#: what the ``world`` block of a world corpus's manifest says of its joints' frame
WORLD_FRAME = ("the source motion's world frame: z up, metres, the joints as the body model "
               "and regressor give them (AMASS: its own trans), no placement, no view")


def world_block(cfg: PipelineConfig) -> dict | None:
    """The manifest's ``world`` block of a world corpus (None for other kinds): the frame
    of its joints and the rig its views are drawn from at training time.

    Parameters
    ----------
    cfg : PipelineConfig, the run's resolved config (its ``rig`` is loaded)
    """
    if corpus_kind(cfg) != WORLD:
        return None
    rig = load_pipeline_rig(cfg.rig)
    return {"frame": WORLD_FRAME,
            "rig": {"spec": cfg.rig, "name": rig.name, "cameras": len(rig.cameras)}}


def derived_seed(seed: int, relpath: str) -> int:
    """A 64-bit seed from the config seed and the input's relative path (stable anywhere)."""
    digest = hashlib.sha256(f"{seed}\0{relpath}".encode()).digest()
    return int.from_bytes(digest[:8], "little")


@dataclass
class ArchiveStages:
    """What every converter of an AMASS archive does before its kind's own step: read a
    file, assign its split, resample it, compute its joints, and account for it
    (``convert``); caches body models and regressors per (model type, gender) for the
    life of the process. A kind defines ``clips(motion)`` and ``planned_frames``."""

    cfg: PipelineConfig
    _joint_set: JointSet | None = None
    _regressors: dict = field(default_factory=dict)
    _synthetic: dict = field(default_factory=dict)  # (model type, gender) -> synthetic?

    def __post_init__(self) -> None:
        self.split_table = load_split_table(self.cfg.splits, self.cfg.source)
        self.limits = ReadLimits(self.cfg.max_frames, int(self.cfg.max_array_mb * 2**20),
                                 self.cfg.max_translation_m)

    @property
    def joint_set(self) -> JointSet:
        if self._joint_set is None:
            self._joint_set = load_joint_set(self.cfg.joint_set)
        return self._joint_set

    def joint_regressor(self, model_type: str, gender: str) -> JointRegressor:
        key = (model_type, gender)
        if key not in self._regressors:
            folder = self.cfg.body_models
            path = find_model_file(folder, model_type, gender)
            dmpl = find_dmpl_file(folder, gender) if self.cfg.dmpls and model_type != "smplx" \
                else None
            model = load_body_model(path, model_type=model_type, gender=gender, dmpl_path=dmpl)
            reg = load_regressor(self.cfg.regressor, model, self.joint_set)
            dtype = torch.float64 if self.cfg.dtype == "float64" else torch.float32
            self._regressors[key] = JointRegressor(model, reg, dtype=dtype)
            self._synthetic[key] = model.synthetic
        return self._regressors[key]

    def resampled_frames(self, source_frames: int, source_fps: float) -> float:
        """About the frames resampling keeps (never more than the source's), for planning.

        Parameters
        ----------
        source_frames : int, frames of the input as recorded
        source_fps : float, Hz, its rate (the config's ``fps`` when the header has none)
        """
        return source_frames * min(1.0, self.cfg.fps / max(source_fps, 1e-6))

    # ------------------------------------------------------------------ stages

    def read(self, root: Path, relpath: str, stream: BinaryIO | None = None) -> Motion:
        """Read one file (through `stream` when it is open already), assign its split,
        apply the fps override (raises BadInput)."""
        cfg = self.cfg
        subset = relpath.split("/", 1)[0] if "/" in relpath else ""
        split = assign_split(subset, self.split_table)
        if split == SKIP:  # before reading: the file is accounted for, not converted
            raise BadInput(skip_reason(subset, self.split_table))
        m = read_motion(root / relpath, root=root, split=split, limits=self.limits,
                        stream=stream)
        if cfg.model_type and m.model_type != cfg.model_type:
            raise BadInput(f"{relpath}: a {m.model_type} motion; this pipeline takes only "
                           f"{cfg.model_type} (config key 'model_type')")
        return apply_fps_override(m, cfg.fps_overrides)

    def resample(self, motion: Motion) -> Motion:
        """To the target rate, interpolating only the joint rotations the regressor uses
        (the others are never read: output identical to a full resample)."""
        needed = self.joint_regressor(motion.model_type, motion.gender).needed_joints
        return resample(motion, self.cfg.fps, allow_upsample=self.cfg.allow_upsample,
                        only_joints=needed)

    def world_joints(self, motion: Motion) -> np.ndarray:
        """(T, J, 3) float64 joints of a resampled motion, metres, its world frame (z-up)."""
        jr = self.joint_regressor(motion.model_type, motion.gender)
        return jr.joints(motion).astype(np.float64)

    def clips(self, motion: Motion) -> tuple[list, str | None]:
        """The clips a corpus of this kind stores of a resampled motion, or ([], reason)."""
        raise NotImplementedError

    def convert(self, root: str | Path, relpath: str, sha256: str | None = None
                ) -> tuple[list, InputRecord]:
        """Clips of one input file and its manifest record. Never raises for bad input.
        sha256: the file's hash when the run listed it: bytes that no longer hash to it
        (or vanish, or change while read) are a skipped input (``sources.amass.MID_RUN``)
        recorded like any unreadable one (0 bytes, no hash)."""
        root = Path(root)
        rec = InputRecord(relpath, 0, "")
        try:
            with open_input(root / relpath, relpath, sha256) as opened:
                rec.bytes, rec.sha256 = opened.bytes, opened.sha256  # the bytes read
                source = self.read(root, relpath, opened.stream)
            rec.model_type, rec.split = source.model_type, source.split
            rec.source_frames, rec.source_fps = source.num_frames, source.fps
            clips, reason = self.clips(self.resample(source))
            rec.synthetic_model = self._synthetic[(source.model_type, source.gender)]
        except InputChanged as exc:  # not the listed bytes: recorded as unreadable
            rec.bytes, rec.sha256 = 0, ""
            clips, reason = [], input_reason(str(exc), relpath)
        except PipelineError as exc:  # BadInput, missing model file, bad regressor...
            clips, reason = [], input_reason(str(exc), relpath)
        except Exception as exc:  # a bug on one file must not lose a whole shard
            clips, reason = [], f"unexpected error: {type(exc).__name__}: {exc}"
        if reason is not None:
            rec.status, rec.reason = "skipped", reason
        rec.clips = len(clips)
        rec.frames = sum(c.num_frames for c in clips)
        return clips, rec


@dataclass
class ViewConverter(ArchiveStages):
    """The ``views`` kind (an ``ArchiveConverter``): turns input files into placed and
    projected views of their clips under one resolved config (the rig cached too)."""

    _rig: Rig | None = None

    @property
    def rig(self) -> Rig:
        if self._rig is None:
            self._rig = load_pipeline_rig(self.cfg.rig)
        return self._rig

    def planned_frames(self, source_frames: int, source_fps: float) -> int:
        """Resampled frames (never more than the source's) times the views of each.

        Parameters
        ----------
        source_frames : int, frames of the input as recorded
        source_fps : float, Hz, its rate (the config's ``fps`` when the header has none)
        """
        return int(self.resampled_frames(source_frames, source_fps)
                   * self.cfg.views_per_sequence)

    def clips(self, motion: Motion) -> tuple[list[Clip], str | None]:
        """All views of all clips of a resampled motion, or ([], reason)."""
        cfg, pc = self.cfg, self.cfg.placement
        joints = self.world_joints(motion)  # (T, J, 3) world, metres
        rng = np.random.default_rng(derived_seed(cfg.seed, motion.relpath))
        out: list[Clip] = []
        reasons = []
        for c0, c1 in _chunks(motion.num_frames, pc.clip_frames, pc.min_clip_frames):
            result = place_sequence(joints[c0:c1], self.rig, rng, pc,
                                    views_per_sequence=cfg.views_per_sequence,
                                    root_joint=self.joint_set.root)
            if result.skipped_reason:
                reasons.append(result.skipped_reason)
            views: Counter[tuple[int, int]] = Counter()  # view number within each clip
            for p, projected in zip(result.placements, result.projections, strict=True):
                span = (p.frame_start + c0, p.frame_stop + c0)
                out.append(self._clip(motion, joints[c0:c1], p, span, views[span],
                                      projected))
                views[span] += 1
        if not out:
            return [], reasons[0] if reasons else "no clip could be placed"
        return out, None

    def _clip(self, motion: Motion, joints: np.ndarray, p: Placement, span: tuple[int, int],
              view: int, projected: Projection) -> Clip:
        """One view of the joints (T, J, 3) of a chunk, as placement projected it (bit for
        bit ``project_view(joints, p)``, which is not run again); `span` is the clip's
        frame range in the whole resampled sequence."""
        placement = dict(p.to_dict(), frame_start=span[0], frame_stop=span[1])
        world = apply_placement(joints, p).astype(np.float32) if self.cfg.keep_world else None
        return Clip(
            clip_id=f"{motion.relpath}#{span[0]}-{span[1]}.{view}", relpath=motion.relpath,
            subset=motion.subset, subject=motion.subject, sequence=motion.sequence,
            split=motion.split, gender=motion.gender, model_type=motion.model_type,
            fps=motion.fps, joint_set=self.joint_set.name, camera=p.camera.to_dict(),
            placement=placement, joints_3d_camera=projected.joints_3d_camera,
            joints_2d=projected.joints_2d, joints_3d_world=world)


@dataclass
class WorldConverter(ArchiveStages):
    """The ``world`` kind (an ``ArchiveConverter``): every input's resampled sequence once
    and whole, its joints in the source's world frame (z-up metres, unplaced): one
    ``WorldClip`` per input. The joints are those ``ViewConverter`` places and projects."""

    def planned_frames(self, source_frames: int, source_fps: float) -> int:
        """Resampled frames (never more than the source's), stored once.

        Parameters
        ----------
        source_frames : int, frames of the input as recorded
        source_fps : float, Hz, its rate (the config's ``fps`` when the header has none)
        """
        return int(self.resampled_frames(source_frames, source_fps))

    def clips(self, motion: Motion) -> tuple[list[WorldClip], str | None]:
        """The whole sequence's world joints as one clip, or ([], reason)."""
        joints = self.world_joints(motion)
        if not np.isfinite(joints).all():
            return [], "the body model gave non-finite joints (check the poses and betas)"
        return [WorldClip(
            clip_id=f"{motion.relpath}#0-{motion.num_frames}", relpath=motion.relpath,
            subset=motion.subset, subject=motion.subject, sequence=motion.sequence,
            split=motion.split, gender=motion.gender, model_type=motion.model_type,
            fps=motion.fps, joint_set=self.joint_set.name,
            joints_3d_world=joints.astype(np.float32))], None


def _chunks(num_frames: int, clip_frames: int, min_frames: int) -> list[tuple[int, int]]:
    """Frame ranges of at most `clip_frames` (0 = whole sequence); a short tail joins the
    previous chunk."""
    if clip_frames <= 0 or num_frames <= clip_frames:
        return [(0, num_frames)]
    edges = list(range(0, num_frames, clip_frames)) + [num_frames]
    if len(edges) > 2 and edges[-1] - edges[-2] < min_frames:
        edges.pop(-2)
    return list(zip(edges[:-1], edges[1:], strict=True))


#: the converter of each corpus kind a pipeline config can ask for (``kinds.corpus_kind``)
CONVERTERS: dict[str, Callable[[PipelineConfig], ArchiveConverter]] = {
    VIEWS: ViewConverter, WORLD: WorldConverter}


def converter_for(cfg: PipelineConfig) -> ArchiveConverter:
    """A converter of the corpus kind `cfg` makes (built per process: it caches models).

    Parameters
    ----------
    cfg : PipelineConfig, the resolved config of the run
    """
    return CONVERTERS[corpus_kind(cfg)](cfg)
