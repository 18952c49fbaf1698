"""Validation windows of a corpus without stored views (a world corpus, ``store: world``):
a view drawn for every window by the training's view rule, once, from a fixed seed, as the
authors validate their AMASS pre-training (a Human3.6M camera drawn per window with their
generator's seed reset every pass).

The windows are those of ``ValidationSet``: a centre every ``centre_stride``-th frame of
every sequence (a multiple of the output stride), s_in drawn per window from the recipe's
input strides with a fixed seed; key-frames lie on the sequence's global frame grid (as
evaluation has them). Views are drawn at pass 0, so every validation of a run scores the
same windows through the same cameras.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from mocap_pipeline.loader import Corpus, PoseWindows, WindowSpec

from .distributed import SINGLE, Ranks
from .evaluate import predict_centre
from .model import UpliftUpsample
from .scores import pose_errors, summarise


class FreshValidationSet:
    """Centre-frame scores over windows with fresh views (see the module docstring).

    Parameters
    ----------
    corpus_dir : str or Path, a corpus with world joints (a world or ``keep_world`` corpus)
    split : str, the validation split
    spec : WindowSpec, the training windows (frames, out_stride, in_strides)
    centre_stride : int, frames between validation centres of a sequence
    seed : int, the draws of s_in and of the views
    view_rule : str, "in_view" or "authors" (``loader.views``)
    view_root_depth_m : (float, float) or None, m, in_view root depths (None: the rig's)
    """

    actions = False  # world corpora (AMASS) carry no action labels

    def __init__(self, corpus_dir: str | Path, split: str, spec: WindowSpec,
                 centre_stride: int, seed: int, *, view_rule: str,
                 view_root_depth_m: tuple[float, float] | None = None) -> None:
        corpus = Corpus(corpus_dir, split, world=True)
        self.perm = torch.as_tensor(np.asarray(corpus.flip_perm), dtype=torch.long)
        self.root = int(corpus.root)
        stride = int(np.lcm(centre_stride, spec.out_stride))  # what PoseWindows evaluates on
        by_stride = [PoseWindows(corpus, replace(spec, eval_stride=int(s_in)), train=False,
                                 centre_stride=stride, seed=seed, views="fresh",
                                 view_rule=view_rule, view_root_depth_m=view_root_depth_m)
                     for s_in in spec.in_strides]
        rng = np.random.default_rng(seed)  # s_in per window, as ValidationSet draws it
        drawn = rng.integers(len(spec.in_strides), size=len(by_stride[0]))
        self.by_stride: list[tuple[PoseWindows, np.ndarray]] = [
            (ds, np.flatnonzero(drawn == k)) for k, ds in enumerate(by_stride)]

    def __len__(self) -> int:
        return sum(len(idx) for _, idx in self.by_stride)

    @torch.no_grad()
    def score(self, model: UpliftUpsample, flip_average: bool = True, batch_size: int = 512,
              device: str | torch.device = "cpu",
              on_batch: Callable[[int], None] | None = None,
              ranks: Ranks = SINGLE) -> dict[str, float]:
        """Frame-wise MPJPE, N-MPJPE and P-MPJPE (mm) of the (flip-averaged) centre output;
        `on_batch` is called with the number of windows of each batch done. Each rank of
        a data-parallel run scores every world-th window of each input stride and the
        predictions are gathered in order (every rank gets one process's scores)."""
        model.eval()
        preds, targets = [], []
        perm = self.perm.to(device)
        for ds, every in self.by_stride:
            idx = every[ranks.rows(len(every))]
            mine = [np.zeros((0, len(self.perm), 3), np.float32)] * 2  # (pred, target)
            for a in range(0, len(idx), batch_size):
                b = ds.batch(idx[a:a + batch_size])
                pred = predict_centre(model, b["pose_2d"].to(device),
                                      b["keyframe_mask"].to(device), perm, flip_average)
                mine = [np.concatenate([mine[0], pred.float().cpu().numpy()]),
                        np.concatenate([mine[1], b["pose_3d"][:, b["pose_3d"].shape[1] // 2]
                                        .cpu().numpy()])]
                if on_batch is not None:
                    on_batch(len(pred))
            preds.append(ranks.join_rows(mine[0], len(every)))
            targets.append(ranks.join_rows(mine[1], len(every)))
        errors = pose_errors(np.concatenate(preds), np.concatenate(targets), self.root)
        out = summarise(errors, None)
        out.pop("frames", None)
        return out
