"""``mocap-pipeline demo --h36m``: a Human3.6M-format corpus without the licensed data.

Other motions than the demo archive's (``synthetic.write_archive``, 56 sequences of 4 s,
seed 18: stands, arm swings, squats, jumps, turns, walks, runs), their joints by the
shipped world-corpus pipeline, 8 per subject of S1, S5, S6, S7, S8 (train) and S9, S11
(test), put on the Human3.6M stage and seen through each subject's real cameras with
detector-like 2D noise (``synthetic.h36m_prepared``), written as the prepared files
people download (``data_3d_h36m.npz``, ``data_2d_h36m_det.npz``) and converted by the
same code as ``mocap-pipeline h36m``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..options import RunOptions

#: write_archive's cycle of motion kinds: sequence i has kind i % 8, subject i // 8
ARCHIVE_KINDS = 8


def h36m_demo(out: Path, fmt: str, options: RunOptions) -> tuple[dict, Path]:
    """(the corpus manifest, its folder ``out/corpus_h36m``) made from the prepared files
    written to ``out/h36m_prepared``; the body models must be in ``out/models``."""
    from ..config import load_config
    from ..runner import run
    from ..shipped_configs import PIPELINE_DIR
    from ..sources.h36m import TEST_SUBJECTS, TRAIN_SUBJECTS
    from ..synthetic import write_archive
    from ..synthetic.h36m_prepared import write_prepared
    from ..targets import write_h36m_corpus

    subjects = TRAIN_SUBJECTS + TEST_SUBJECTS
    archive = write_archive(out / "amass_h36m", ARCHIVE_KINDS * len(subjects), 4.0, seed=18)
    cfg = load_config(PIPELINE_DIR / "amass_h36m_world.yaml", input=str(archive),
                      body_models=str(out / "models"), output=str(out / "h36m_world"),
                      regressor="h36m17")
    run(cfg, RunOptions(workers=options.workers, overwrite=True, progress=options.progress))
    files = write_prepared(world_motions(Path(cfg.output), subjects), out / "h36m_prepared",
                           min_frames=61)
    print(f"synthetic Human3.6M prepared files (NOT Human3.6M): {files.data_3d}, "
          f"{files.data_2d} (2D detector-like noise: mean {files.stats['mean_px']:.1f} px, "
          f"99th percentile {files.stats['p99_px']:.1f} px)")
    corpus = out / "corpus_h36m"
    return write_h36m_corpus(files.data_3d, corpus, files.data_2d, fmt), corpus


def world_motions(world: Path, subjects: tuple[str, ...] | list[str],
                  actions: dict[str, str] | None = None) -> dict[str, dict[str, np.ndarray]]:
    """{subject: {action: (T, J, 3) world joints, m}} of a world corpus of
    ``synthetic.write_archive``'s sequences (``<i>_<kind>_poses.npz``: subject i //
    ARCHIVE_KINDS).

    Parameters
    ----------
    world : Path, the world corpus folder
    subjects : the subject names, in archive order
    actions : {kind: action name}: only those kinds (None: every kind, title-cased:
        ``arm_swing`` -> ``ArmSwing``)
    """
    from ..loader import Corpus

    corpus = Corpus(world, None, world=True)
    out: dict[str, dict[str, np.ndarray]] = {s: {} for s in subjects}
    for si, shard in enumerate(corpus.shards):
        arrays = corpus.shard_arrays(si)
        for clip, rel in zip(shard.clip_ids.tolist(), shard.sources.tolist(), strict=True):
            index, kind = Path(rel).name.split("_poses")[0].split("_", 1)
            if actions is not None and kind not in actions:
                continue
            action = actions[kind] if actions is not None else \
                "".join(word.title() for word in kind.split("_"))
            lo, hi = arrays["offsets"][clip], arrays["offsets"][clip + 1]
            out[subjects[int(index) // ARCHIVE_KINDS]][action] = \
                arrays["joints_3d_world"][lo:hi]
    return out
