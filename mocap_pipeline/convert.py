"""One input file to clips: read -> resample -> joints -> placement -> projection.

The stages are plain functions on records; this module strings them together for one
AMASS file and accounts for it (processed, or skipped with a one-line reason). Where it
runs (this process, a joblib worker, a Dask worker) is the runner's business.
``converter_for(cfg)`` picks the converter of the config's corpus kind (``kinds``).
"""

from __future__ import annotations

import hashlib
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from .body import find_dmpl_file, find_model_file, load_body_model
from .body.joints import JointRegressor
from .cameras import Rig, load_rig
from .config import PipelineConfig
from .errors import BadInput, PipelineError, input_reason
from .files import sha256_file
from .kinds import VIEWS, ArchiveConverter, corpus_kind
from .placement import Placement, apply_placement, place_sequence
from .projection import project_view
from .records import Clip, InputRecord, Motion
from .regressors import JointSet, load_joint_set, load_regressor
from .resample import apply_fps_override, resample
from .sources.amass import ReadLimits, read_motion
from .sources.mpi_inf_3dhp import training_rig
from .sources.splits import SKIP, assign_split, load_split_table, skip_reason


def load_pipeline_rig(spec: str) -> Rig:
    """The rig a config's ``rig`` names: a shipped rig, a rig YAML, or an MPI-INF-3DHP
    ``camera.calibration`` file (the dataset's own format, read by its source)."""
    if spec.endswith(".calibration"):
        return training_rig(spec, name=Path(spec).stem)
    return load_rig(spec)


def derived_seed(seed: int, relpath: str) -> int:
    """A 64-bit seed from the config seed and the input's relative path (stable anywhere)."""
    digest = hashlib.sha256(f"{seed}\0{relpath}".encode()).digest()
    return int.from_bytes(digest[:8], "little")


@dataclass
class ViewConverter:
    """The ``views`` kind (an ``ArchiveConverter``): turns input files into placed and
    projected views of their clips under one resolved config; caches body models,
    regressors and the rig per (model type, gender) for the life of the process."""

    cfg: PipelineConfig
    _joint_set: JointSet | None = None
    _rig: Rig | None = None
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

    @property
    def rig(self) -> Rig:
        if self._rig is None:
            self._rig = load_pipeline_rig(self.cfg.rig)
        return self._rig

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

    def planned_frames(self, source_frames: int, source_fps: float) -> int:
        """Resampled frames (never more than the source's) times the views of each.

        Parameters
        ----------
        source_frames : int, frames of the input as recorded
        source_fps : float, Hz, its rate (the config's ``fps`` when the header has none)
        """
        cfg = self.cfg
        return int(source_frames * min(1.0, cfg.fps / max(source_fps, 1e-6))
                   * cfg.views_per_sequence)

    # ------------------------------------------------------------------ stages

    def read(self, root: Path, relpath: str) -> Motion:
        """Read one file, assign its split, apply the fps override (raises BadInput)."""
        cfg = self.cfg
        subset = relpath.split("/", 1)[0] if "/" in relpath else ""
        split = assign_split(subset, self.split_table)
        if split == SKIP:  # before reading: the file is accounted for, not converted
            raise BadInput(skip_reason(subset, self.split_table))
        m = read_motion(root / relpath, root=root, split=split, limits=self.limits)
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

    def clips(self, motion: Motion) -> tuple[list[Clip], str | None]:
        """All views of all clips of a resampled motion, or ([], reason)."""
        cfg, pc = self.cfg, self.cfg.placement
        jr = self.joint_regressor(motion.model_type, motion.gender)
        joints = jr.joints(motion).astype(np.float64)  # (T, J, 3) world, metres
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
            for p in result.placements:
                span = (p.frame_start + c0, p.frame_stop + c0)
                out.append(self._clip(motion, joints[c0:c1], p, span, views[span]))
                views[span] += 1
        if not out:
            return [], reasons[0] if reasons else "no clip could be placed"
        return out, None

    def _clip(self, motion: Motion, joints: np.ndarray, p: Placement, span: tuple[int, int],
              view: int) -> Clip:
        """One view: project the placed joints (T, J, 3) of a chunk; `span` is the clip's
        frame range in the whole resampled sequence."""
        j3d, j2d = project_view(joints, p)
        placement = dict(p.to_dict(), frame_start=span[0], frame_stop=span[1])
        world = apply_placement(joints, p).astype(np.float32) if self.cfg.keep_world else None
        return Clip(
            clip_id=f"{motion.relpath}#{span[0]}-{span[1]}.{view}", relpath=motion.relpath,
            subset=motion.subset, subject=motion.subject, sequence=motion.sequence,
            split=motion.split, gender=motion.gender, model_type=motion.model_type,
            fps=motion.fps, joint_set=self.joint_set.name, camera=p.camera.to_dict(),
            placement=placement, joints_3d_camera=j3d.astype(np.float32),
            joints_2d=j2d.astype(np.float32), joints_3d_world=world)

    def convert(self, root: str | Path, relpath: str, sha256: str | None = None
                ) -> tuple[list[Clip], InputRecord]:
        """Clips of one input file and its manifest record. Never raises for bad input.
        sha256: the file's hash when the caller has it already."""
        root = Path(root)
        path = root / relpath
        rec = InputRecord(relpath, path.stat().st_size, sha256 or sha256_file(path))
        try:
            source = self.read(root, relpath)
            rec.model_type, rec.split = source.model_type, source.split
            rec.source_frames, rec.source_fps = source.num_frames, source.fps
            clips, reason = self.clips(self.resample(source))
            rec.synthetic_model = self._synthetic[(source.model_type, source.gender)]
        except PipelineError as exc:  # BadInput, missing model file, bad regressor...
            clips, reason = [], input_reason(str(exc), relpath)
        except Exception as exc:  # a bug on one file must not lose a whole shard
            clips, reason = [], f"unexpected error: {type(exc).__name__}: {exc}"
        if reason is not None:
            rec.status, rec.reason = "skipped", reason
        rec.clips = len(clips)
        rec.frames = sum(c.num_frames for c in clips)
        return clips, rec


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
CONVERTERS: dict[str, Callable[[PipelineConfig], ArchiveConverter]] = {VIEWS: ViewConverter}


def converter_for(cfg: PipelineConfig) -> ArchiveConverter:
    """A converter of the corpus kind `cfg` makes (built per process: it caches models).

    Parameters
    ----------
    cfg : PipelineConfig, the resolved config of the run
    """
    return CONVERTERS[corpus_kind(cfg)](cfg)
