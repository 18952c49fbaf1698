"""A regressor's rows as a table a person can read: weights, and where each joint lands on
the rest pose (which side of the body, which of the model's own joints is nearest)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..skeleton import BODY_NAMES, joint_names
from .regressor import Regressor, evaluate

if TYPE_CHECKING:
    from ..body.model import BodyModel

#: |x| below this (metres from the pelvis, rest pose) counts as the body's midline
MIDLINE_M = 0.02


def expected_sides(reg: Regressor) -> list[str]:
    """Per row ``left`` / ``right`` (flip pairs of the joint set) or ``mid``."""
    js = reg.joint_set
    sides = ["mid"] * js.num_joints
    for lt, rt in zip(js.flip_left, js.flip_right, strict=True):
        sides[lt], sides[rt] = "left", "right"
    return sides


def row_table(reg: Regressor, model: BodyModel) -> list[str]:
    """One line per row: index, joint, weight sum, vertices used, side and x on the rest
    pose (model frame: the body's left is +x, metres from the pelvis), expected side, and
    the model's nearest own joint. Lines whose side is wrong end in ``<- expected ...``."""
    skeleton = model.rest_joints()  # (K, 3) metres, model frame
    rest = evaluate(reg, model.v_template[None], skeleton[None])[0]  # (J, 3)
    x = rest[:, 0] - skeleton[0, 0]
    names = joint_names(model.model_type)[:len(BODY_NAMES)]
    vsum = reg.vertex_weights.sum(1)
    ksum = np.zeros_like(vsum) if reg.kinematic_weights is None else \
        reg.kinematic_weights.sum(1)
    lines = [f"{'row':>3}  {'joint':<16}{'sum':>7}{'vertices':>10}  {'side':<6}"
             f"{'x (m)':>8}  nearest model joint"]
    for j, (name, want) in enumerate(zip(reg.joint_set.names, expected_sides(reg),
                                         strict=True)):
        side = "mid" if abs(x[j]) < MIDLINE_M else "left" if x[j] > 0 else "right"
        d = np.linalg.norm(skeleton[: len(names)] - rest[j], axis=1)
        near = f"{names[int(d.argmin())]} ({100 * d.min():.1f} cm)"
        flag = "" if side == want or want == "mid" else f"  <- expected {want}"
        lines.append(f"{j:>3}  {name:<16}{vsum[j] + ksum[j]:>7.3f}"
                     f"{int(np.count_nonzero(reg.vertex_weights[j])):>10}  {side:<6}"
                     f"{x[j]:>+8.3f}  {near}{flag}")
    return lines
