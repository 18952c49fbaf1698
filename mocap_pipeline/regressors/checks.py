"""Regressor checks: shapes, weights, and the left/right swap detector."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..errors import ConfigError
from ..skeleton import BODY_NAMES, joint_names
from .regressor import DEFAULT_TOLERANCE, Regressor, evaluate
from .shipped import YAML_SUFFIXES
from .topology import detect_topology

if TYPE_CHECKING:
    from ..body.model import BodyModel


def check_topology(reg: Regressor, body_model) -> None:
    detected = detect_topology(body_model)
    if reg.topology != detected:
        raise ConfigError(
            f"{reg.source}: regressor is for the {reg.topology} mesh but body model "
            f"{body_model.path} has the {detected} mesh; give the shipped name without the "
            f"topology (e.g. '{reg.joint_set.name}') to get the file for this model")


def check_regressor(regressor: Regressor, body_model: BodyModel,
                    tolerance: float = DEFAULT_TOLERANCE) -> None:
    """Raise ConfigError unless `regressor` fits `body_model` and looks like joints.

    Checks: shapes (J, V) / (J, K) against the model and the joint set, finite and
    non-negative weights, no empty rows, row sums within `tolerance` of 1, and that the
    set's left joints regress to the body's left side (+x) of the rest pose (and right
    ones to -x); mirrored legs or arms are reported with the ``row_order`` that fixes them."""
    _check_shapes(regressor, body_model)
    _check_values(regressor, tolerance)
    check_sides(regressor, body_model)


def _check_shapes(reg: Regressor, model) -> None:
    vw, js = reg.vertex_weights, reg.joint_set
    if vw.ndim != 2 or vw.shape[1] != model.num_vertices:
        raise ConfigError(f"{reg.source}: regressor has shape {vw.shape}, i.e. "
                          f"{vw.shape[-1]} vertices, but the {model.model_type} body model "
                          f"{model.path} has {model.num_vertices} vertices (another mesh "
                          "topology?)")
    if vw.shape[0] != js.num_joints:
        raise ConfigError(f"{reg.source}: regressor has {vw.shape[0]} rows but joint set "
                          f"{js.name} has {js.num_joints} joints")
    kw = reg.kinematic_weights
    if kw is not None and kw.shape != (js.num_joints, model.num_joints):
        raise ConfigError(f"{reg.source}: kinematic weights have shape {kw.shape}, expected "
                          f"({js.num_joints}, {model.num_joints}) for the {model.model_type} "
                          "skeleton")


def _row_label(reg: Regressor, j: int) -> str:
    return f"row {j} ({reg.joint_set.names[j]})"


def _check_values(reg: Regressor, tolerance: float) -> None:
    parts = [reg.vertex_weights]
    if reg.kinematic_weights is not None:
        parts.append(reg.kinematic_weights)
    if not all(np.isfinite(p).all() for p in parts):
        raise ConfigError(f"{reg.source}: regressor holds NaN or inf")
    for p in parts:
        neg = np.argwhere(p < 0)
        if len(neg):
            j, c = neg[0]
            raise ConfigError(f"{reg.source}: {len(neg)} negative weight(s), e.g. "
                              f"{_row_label(reg, j)} column {c} = {p[j, c]:.4g}; regressor "
                              "weights must be >= 0")
    vsum = reg.vertex_weights.sum(1)
    ksum = np.zeros_like(vsum) if reg.kinematic_weights is None else reg.kinematic_weights.sum(1)
    empty = [j for j in range(reg.num_joints) if vsum[j] == 0 and ksum[j] == 0]
    if empty:
        raise ConfigError(f"{reg.source}: empty " + ", ".join(_row_label(reg, j) for j in empty)
                          + ": every joint needs vertex or skeleton weights")
    total = vsum + ksum
    bad = np.flatnonzero(np.abs(total - 1.0) > tolerance)
    if len(bad):
        rows = ", ".join(f"{_row_label(reg, j)} sums to {total[j]:.4f}" for j in bad[:6])
        raise ConfigError(f"{reg.source}: row sums must be 1 +- {tolerance:g} (weights of a "
                          f"joint average the body): {rows}" + (" ..." if len(bad) > 6 else ""))


def check_sides(regressor: Regressor, body_model: BodyModel) -> None:
    """Left/right swap detector on the rest pose (T-pose, model frame, left side = +x).

    Each flip pair (left l, right r) must regress to x_l > pelvis > x_r. Pairs seen on the
    opposite sides are mirrored rows: the message names them and gives the row order that
    swaps them back. Pairs on one side (or on the midline) are reported as such."""
    js = regressor.joint_set
    skeleton = body_model.rest_joints()
    rest = evaluate(regressor, body_model.v_template[None], skeleton[None])[0]
    x = rest[:, 0] - skeleton[0, 0]
    swapped = [(lt, rt) for lt, rt in zip(js.flip_left, js.flip_right, strict=True)
               if x[lt] < 0 < x[rt]]
    wrong = [(lt, rt) for lt, rt in zip(js.flip_left, js.flip_right, strict=True)
             if not (x[lt] > 0 > x[rt]) and (lt, rt) not in swapped]
    if swapped:
        raise ConfigError(_swap_message(regressor, body_model, swapped, rest, skeleton))
    if wrong:
        pairs = "; ".join(f"{_row_label(regressor, lt)} at x = {x[lt]:+.3f} m and "
                          f"{_row_label(regressor, rt)} at x = {x[rt]:+.3f} m" for lt, rt in wrong)
        raise ConfigError(f"{regressor.source}: left and right joints are not on opposite "
                          f"sides of the rest pose of {body_model.path} (left joints belong at "
                          f"+x, right ones at -x, relative to the pelvis): {pairs}; the rows do "
                          f"not match joint set {js.name}")


def _swap_message(reg: Regressor, model, swapped: list[tuple[int, int]], rest: np.ndarray,
                  skeleton: np.ndarray) -> str:
    js = reg.joint_set
    perm = list(range(js.num_joints))
    for lt, rt in swapped:
        perm[lt], perm[rt] = rt, lt
    base = reg.row_order if reg.row_order is not None else list(range(js.num_joints))
    order = [base[i] for i in perm]
    names = joint_names(model.model_type)[:len(BODY_NAMES)]

    def near(j: int) -> str:  # the model's own joint closest to a regressed one
        d = np.linalg.norm(skeleton[: len(names)] - rest[j], axis=1)
        return f"{100 * d.min():.1f} cm from the model's {names[int(d.argmin())]}"

    rights = ", ".join(f"{r} ({js.names[r]}, {near(r)})" for _, r in swapped)
    lefts = ", ".join(f"{lt} ({js.names[lt]}, {near(lt)})" for lt, _ in swapped)
    head = (f"{reg.source}: left/right swap: on the rest pose of {model.path} rows {rights} "
            f"lie on the body's left side (+x) and rows {lefts} on its right side (-x): the "
            "rows are mirrored (the SPIN copy of the Human3.6M regressor has its legs in this "
            "order). ")
    if reg.source == "array":
        return head + f"Fix: pass array[{perm}] instead."
    if reg.source == "kinematic" or reg.source.endswith(YAML_SUFFIXES):
        return head + "Fix: swap the entries of those joints in the file."
    if reg.sidecar:
        return head + f"Fix: write the line `row_order: {order}` in {reg.sidecar}."
    sidecar = Path(reg.source).with_suffix(".yaml")
    return head + (f"Fix: create {sidecar} beside the matrix with the lines "
                   f"`joint_set: {js.name}` and `row_order: {order}`.")
