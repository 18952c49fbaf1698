"""Fit a sparse, non-negative joint regressor to paired (mesh, joint) data.

For each joint j the fit looks for at most k vertices and weights w >= 0, sum w = 1, with

    joint_j(frame) ~= sum_i w_i vertex_i(frame)        over all frames.

Because the weights sum to 1 the residual is sum_i w_i (vertex_i - joint_j), so with the
candidate offsets d_i = vertex_i - joint_j stacked over frames the problem is to find the
point of the convex hull of the d_i nearest the origin, using at most k of them:

1. dense start: least squares on the probability simplex over all candidates, plus a
   small ridge that grows with each vertex's distance from the joint (so that among the
   many near-exact mixtures the nearby, spread-out one is found);
2. pruning: repeatedly drop the smallest weights (a quarter of the excess at a time) and
   re-solve, until k vertices are left;
3. exchange rounds: swap one chosen vertex for another while the residual drops (the
   swaps tried are screened by their Frank-Wolfe mixing step);
4. the final weights of the chosen vertices are re-solved on every frame, without ridge.

Every solve is an active-set method for least squares on the simplex
(``simplex_lstsq``), so w >= 0 and sum w = 1 hold exactly, not through a penalty row.
Scipy is not needed. Command line: ``mocap-pipeline fit-regressor`` calls ``main_fit``.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import yaml

from ..errors import ConfigError
from ..files import write_bytes
from .joint_sets import load_joint_set
from .matrix import write_matrix_npz


def simplex_lstsq(gram: np.ndarray, lin: np.ndarray, start: int | None = None,
                  init: np.ndarray | None = None, max_iter: int = 1000) -> np.ndarray:
    """argmin_w 0.5 w'Gw - h'w  subject to w >= 0 and sum(w) = 1 (active-set method).

    gram: (n, n) symmetric positive semi-definite G; lin: (n,) h. The iteration starts
    from `init` (a point of the simplex, its non-zeros the first active set) or else from
    the vertex `start` (default: the best single one). Returns w (n,). Singular G
    (duplicate or collinear columns) is fine: sub-problems fall back to least squares.
    """
    g = np.asarray(gram, dtype=np.float64)
    h = np.asarray(lin, dtype=np.float64)
    if init is None:
        init = np.zeros(len(h))
        init[int(np.argmin(0.5 * np.diag(g) - h)) if start is None else start] = 1.0
    scale = max(float(np.abs(np.diag(g)).max()), float(np.abs(h).max()), 1e-300)
    return _active_set(lambda act: g[np.ix_(act, act)], lambda w, act: g[:, act] @ w[act] - h,
                       h, init, scale, max_iter)


def _active_set(sub_gram: Callable, gradient: Callable, lin: np.ndarray, init: np.ndarray,
                scale: float, max_iter: int) -> np.ndarray:
    """Primal active-set iteration for the simplex QP (Lawson-Hanson style).

    sub_gram(active) -> G restricted to the active set; gradient(w, active) -> (n,) G w - h
    for w supported on `active`. Each step solves the equality-constrained problem on the
    active set; a negative weight means stepping back to the boundary and dropping the
    blocking vertex; otherwise the vertex whose KKT multiplier is most negative joins."""
    w = np.asarray(init, dtype=np.float64).copy()
    active = [int(i) for i in np.flatnonzero(w > 0)]
    for _ in range(max_iter):
        s = _equality_solve(sub_gram(active), lin[active])
        if s.min() > 0:
            w[:] = 0.0
            w[active] = s
            grad = gradient(w, active)
            nu = float(grad[active].mean())  # the sum-to-1 multiplier: grad = nu on the set
            slack = grad - nu
            slack[active] = np.inf
            i = int(np.argmin(slack))
            if slack[i] >= -1e-12 * scale:  # KKT holds: no vertex would lower the cost
                break
            active.append(i)
            continue
        cur = w[active]
        neg = s <= 0
        alpha = float(np.min(cur[neg] / (cur[neg] - s[neg])))
        cur = cur + alpha * (s - cur)
        keep = cur > 1e-14
        keep[np.argmin(np.where(neg, cur, np.inf))] = False  # at least the blocking one
        w[:] = 0.0
        active = [a for a, k in zip(active, keep, strict=True) if k]
        w[active] = cur[keep] / cur[keep].sum()
    return w


def _equality_solve(g: np.ndarray, h: np.ndarray) -> np.ndarray:
    """Minimiser (m,) of 0.5 s'Gs - h's with sum(s) = 1 (KKT system; lstsq if singular)."""
    m = len(h)
    if m == 1:
        return np.ones(1)
    kkt = np.zeros((m + 1, m + 1))
    kkt[:m, :m] = g
    kkt[:m, m] = -1.0
    kkt[m, :m] = 1.0
    rhs = np.append(h, 1.0)
    try:
        sol = np.linalg.solve(kkt, rhs)
        if np.allclose(kkt @ sol, rhs, rtol=1e-9, atol=1e-12 * np.abs(kkt).max()):
            return sol[:m]
    except np.linalg.LinAlgError:
        pass
    return np.linalg.lstsq(kkt, rhs, rcond=None)[0][:m]


def _dense_start(offsets: np.ndarray, sq: np.ndarray, locality: float) -> np.ndarray:
    """(C,) simplex weights minimising |sum w_i d_i|^2 + locality sum sq_i w_i^2 over all
    candidates (the Gram matrix is never formed: products go through the offsets)."""
    ridge = locality * sq
    init = np.zeros(len(sq))
    init[int(np.argmin(sq))] = 1.0

    def sub_gram(act):
        d = offsets[act]
        return d @ d.T + np.diag(ridge[act])

    def gradient(w, act):
        return offsets @ (w[act] @ offsets[act]) + ridge * w

    return _active_set(sub_gram, gradient, np.zeros(len(sq)), init, float(sq.max()), 5000)


def _prune(offsets: np.ndarray, sq: np.ndarray, w: np.ndarray, k: int,
           locality: float) -> list[int]:
    """Drop the smallest weights of `w` (a quarter of the excess at a time), re-solving
    with the same ridge, until at most k vertices are left; returns their ids."""
    support = [int(i) for i in np.flatnonzero(w > 0)]
    while len(support) > k:
        order = np.argsort(w[support], kind="stable")
        drop = max(1, (len(support) - k) // 4)
        support = sorted(support[i] for i in order[drop:])
        d = offsets[support]
        sub = simplex_lstsq(d @ d.T + np.diag(locality * sq[support]), np.zeros(len(support)),
                            init=w[support] / w[support].sum())
        w = np.zeros(len(sq))
        w[support] = sub
        support = [i for i in support if w[i] > 0]
    return support


def _solve(offsets: np.ndarray, subset: list[int]) -> tuple[float, np.ndarray]:
    """Simplex least squares on `subset` of the candidate offsets (C, M): (cost, (m,))."""
    d = offsets[subset]
    g = d @ d.T
    w = simplex_lstsq(g, np.zeros(len(subset)))
    return float(w @ g @ w), w


def _mixing_gain(offsets: np.ndarray, sq: np.ndarray, chosen: list[int],
                 w: np.ndarray) -> np.ndarray:
    """(C,) residual decrease of one mixing step w <- (1 - t) w + t e_i, the best t in
    [0, 1] (a Frank-Wolfe step): a cheap screen of which vertex to swap in.
    sq: (C,) squared norms of the offsets."""
    p = w @ offsets[chosen]  # (M,) current residual
    gp = offsets @ p  # <d_i, p>
    q = float(p @ p)
    toward = q - gp  # > 0: moving weight to i shortens p
    gain = np.where(toward > 0, toward ** 2 / np.maximum(sq - 2 * gp + q, 1e-300), 0.0)
    gain[chosen] = 0.0
    return gain


def _exchange(offsets: np.ndarray, sq: np.ndarray, chosen: list[int], rounds: int,
              screen: int) -> tuple[list[int], np.ndarray]:
    """Improve a support by single swaps (one out, one in) while the cost drops."""
    cost, w = _solve(offsets, chosen)
    tiny = 1e-20 * float(sq.max())
    for _ in range(rounds):
        if cost <= tiny:
            break
        swap = _best_exchange(offsets, sq, chosen, cost, screen)
        if swap is None:
            break
        chosen, cost, w = swap
    return chosen, w


def _best_exchange(offsets: np.ndarray, sq: np.ndarray, chosen: list[int], cost: float,
                   screen: int):
    """The single swap lowering the cost most, as (support, cost, weights), or None; for
    each removal only the `screen` best mixing steps from the remaining set are tried."""
    best = None
    for pos in range(len(chosen)):
        rest = chosen[:pos] + chosen[pos + 1:]
        if not rest:
            break
        _, w_rest = _solve(offsets, rest)
        gain = _mixing_gain(offsets, sq, rest, w_rest)
        gain[chosen[pos]] = 0.0
        for i in np.argsort(-gain, kind="stable")[:screen]:
            if gain[i] <= 0:
                break
            c, w = _solve(offsets, rest + [int(i)])
            if c < cost * (1 - 1e-9) and (best is None or c < best[0]):
                best = (c, rest + [int(i)], w)
    if best is None:
        return None
    keep = best[2] > 0
    return [i for i, k in zip(best[1], keep, strict=True) if k], best[0], best[2][keep]


def select_vertices(offsets: np.ndarray, k: int, locality: float = 1e-4, rounds: int = 5,
                    screen: int = 16) -> np.ndarray:
    """Ids (<= k,) of the candidates chosen for one joint (dense start, prune, exchange).

    offsets: (C, M) candidate offsets d_i = vertex_i - joint, frames stacked, metres."""
    sq = (offsets ** 2).sum(1)
    support = _prune(offsets, sq, _dense_start(offsets, sq, locality), k, locality)
    support, w = _exchange(offsets, sq, support, rounds, screen)
    return np.array(sorted(i for i, x in zip(support, w, strict=True) if x > 0), dtype=np.int64)


def _mean_distances(vertices: np.ndarray, joint: np.ndarray, chunk: int = 256) -> np.ndarray:
    """(V,) mean over frames of |vertex - joint| in metres; chunked to bound memory."""
    total = np.zeros(vertices.shape[1])
    for s in range(0, len(vertices), chunk):
        total += np.linalg.norm(vertices[s:s + chunk] - joint[s:s + chunk, None], axis=2).sum(0)
    return total / len(vertices)


def fit_regressor(vertices: np.ndarray, joints: np.ndarray, k: int = 8,
                  candidates: int | None = None, select_frames: int = 200,
                  locality: float = 1e-4,
                  names: list[str] | None = None) -> tuple[np.ndarray, dict]:
    """Sparse non-negative regressor from pairs.

    vertices: (N, V, 3) posed meshes, metres; joints: (N, J, 3) target joints, same frame.
    k: most vertices per joint. candidates: only the vertices with the smallest mean
    distance to each joint are considered (None: all; a vertex with a small weight may be
    far from its joint in strongly bent poses, so keep this generous). select_frames: the
    vertex choice uses at most this many evenly spread frames (its cost grows with them);
    the final weights use every frame. locality: ridge weight of the dense start (per
    vertex, times its squared distance to the joint). names: (J,) joint names for the report.
    Returns weights (J, V) float64 (rows sum to 1, at most k non-zeros) and a report:
    per-joint ``rms_mm`` / ``max_mm`` (fit error on all pairs, Euclidean, millimetres),
    ``vertices`` (non-zeros), their means, ``k`` and ``num_pairs``.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    joints = np.asarray(joints, dtype=np.float64)
    _check_pairs(vertices, joints, k)
    n, v, _ = vertices.shape
    num_j = joints.shape[1]
    names = list(names) if names is not None else [str(j) for j in range(num_j)]
    if len(names) != num_j:
        raise ConfigError(f"{len(names)} joint names for {num_j} joints")
    frames = np.unique(np.linspace(0, n - 1, min(n, select_frames)).round().astype(int))
    sel_v, sel_j = vertices[frames], joints[frames]
    weights = np.zeros((num_j, v))
    for j in range(num_j):
        pool = np.arange(v)
        if candidates is not None and candidates < v:
            near = _mean_distances(sel_v, sel_j[:, j])
            pool = np.sort(np.argsort(near, kind="stable")[:candidates])
        offsets = _offsets(sel_v, sel_j[:, j], pool)
        support = pool[select_vertices(offsets, k, locality)]
        weights[j, support] = _refit(vertices, joints[:, j], support)
    return weights, fit_report(weights, vertices, joints, names, k)


def _offsets(vertices: np.ndarray, joint: np.ndarray, pool: np.ndarray) -> np.ndarray:
    """(C, 3 N) offsets vertex - joint of the pool's vertices, frames stacked, metres."""
    return (vertices[:, pool] - joint[:, None]).transpose(1, 0, 2).reshape(len(pool), -1)


def _refit(vertices: np.ndarray, joint: np.ndarray, support: np.ndarray) -> np.ndarray:
    """Simplex weights (m,) of the chosen vertices fitted on every frame."""
    d = _offsets(vertices, joint, support)
    return simplex_lstsq(d @ d.T, np.zeros(len(support)))


def _check_pairs(vertices: np.ndarray, joints: np.ndarray, k: int) -> None:
    if vertices.ndim != 3 or vertices.shape[2] != 3:
        raise ConfigError(f"vertices must be (N, V, 3), got {vertices.shape}")
    if joints.ndim != 3 or joints.shape[2] != 3 or joints.shape[0] != vertices.shape[0]:
        raise ConfigError(f"joints must be (N, J, 3) with N = {vertices.shape[0]} like the "
                          f"vertices, got {joints.shape}")
    if not (np.isfinite(vertices).all() and np.isfinite(joints).all()):
        raise ConfigError("pairs hold NaN or inf")
    if k < 1:
        raise ConfigError(f"k must be >= 1, got {k}")


def fit_report(weights: np.ndarray, vertices: np.ndarray, joints: np.ndarray,
               names: list[str], k: int) -> dict:
    """Per-joint fit error (mm) of `weights` (J, V) on pairs (N, V, 3) / (N, J, 3)."""
    pred = np.einsum("jv,nvc->njc", weights, vertices)
    err = np.linalg.norm(pred - joints, axis=2) * 1000.0  # (N, J) mm
    rms = np.sqrt((err ** 2).mean(0))
    return {
        "k": int(k),
        "num_pairs": int(len(vertices)),
        "joints": list(names),
        "rms_mm": [round(float(x), 4) for x in rms],
        "max_mm": [round(float(x), 4) for x in err.max(0)],
        "vertices": [int(x) for x in (weights > 0).sum(1)],
        "mean_rms_mm": round(float(rms.mean()), 4),
        "max_rms_mm": round(float(rms.max()), 4),
    }


def format_report(report: dict) -> str:
    """The fit report as a small text table."""
    lines = [f"{'joint':<16} {'rms mm':>9} {'max mm':>9} {'vertices':>8}"]
    for name, rms, mx, nv in zip(report["joints"], report["rms_mm"], report["max_mm"],
                                 report["vertices"], strict=True):
        lines.append(f"{name:<16} {rms:9.3f} {mx:9.3f} {nv:8d}")
    lines.append(f"mean rms {report['mean_rms_mm']:.3f} mm, worst joint "
                 f"{report['max_rms_mm']:.3f} mm, {report['num_pairs']} pairs, k = {report['k']}")
    return "\n".join(lines)


def write_dense_regressor(path: str | Path, weights: np.ndarray, joint_set_name: str,
                          report: dict | None = None, description: str = "") -> Path:
    """Write ``<path>.npz`` (array ``weights`` (J, V)) and ``<path>.yaml`` beside it.

    The YAML names the joint set, marks the matrix as fitted (approximate: false) and
    records the fit report. Returns the ``.npz`` path, loadable with ``load_regressor``."""
    path = Path(path)
    if path.suffix != ".npz":
        path = path.with_name(path.name + ".npz")
    js = load_joint_set(joint_set_name)
    weights = np.asarray(weights, dtype=np.float64)
    if weights.ndim != 2 or weights.shape[0] != js.num_joints:
        raise ConfigError(f"weights have shape {weights.shape}; joint set {js.name} has "
                          f"{js.num_joints} joints")
    write_matrix_npz(path, weights)
    meta = {"name": path.stem, "joint_set": joint_set_name, "approximate": False,
            "source": "mocap_pipeline.regressors.fitting",
            "description": description or "sparse non-negative regressor fitted to pairs"}
    if report is not None:
        meta["fit"] = {key: report[key] for key in
                       ("k", "num_pairs", "mean_rms_mm", "max_rms_mm") if key in report}
        if "rms_mm" in report:
            meta["fit"]["rms_mm"] = dict(zip(js.names, report["rms_mm"], strict=True))
    write_bytes(path.with_suffix(".yaml"), yaml.safe_dump(meta, sort_keys=False).encode())
    return path


def _load_pairs(path: Path) -> tuple[np.ndarray, np.ndarray]:
    try:
        with np.load(path, allow_pickle=False) as z:
            missing = [k for k in ("vertices", "joints") if k not in z.files]
            if missing:
                raise ConfigError(f"{path}: missing array(s) {', '.join(missing)} (found "
                                  f"{', '.join(z.files)}); expected vertices (N, V, 3) and "
                                  "joints (N, J, 3)")
            return z["vertices"], z["joints"]
    except (OSError, ValueError) as exc:
        raise ConfigError(f"{path}: unreadable pairs file ({exc})") from None


def main_fit(argv: list[str] | None = None) -> int:
    """Command entry: fit a regressor to ``--pairs`` and write ``--output`` (.npz + .yaml).

    Prints the fit report; returns 0. Bad inputs raise ConfigError (the CLI reports it)."""
    ap = argparse.ArgumentParser(prog="mocap-pipeline fit-regressor",
                                 description="Fit a sparse non-negative joint regressor.")
    ap.add_argument("--pairs", required=True, type=Path,
                    help=".npz with vertices (N, V, 3) and joints (N, J, 3), metres")
    ap.add_argument("--joint-set", required=True, help="joint set of the rows (name or YAML)")
    ap.add_argument("--k", type=int, default=8, help="most vertices per joint (default 8)")
    ap.add_argument("--candidates", type=int, default=None,
                    help="consider only this many vertices nearest each joint (default: all)")
    ap.add_argument("--output", required=True, type=Path, help="output .npz path")
    ap.add_argument("--description", default="", help="text for the YAML beside the matrix")
    args = ap.parse_args(argv)
    js = load_joint_set(args.joint_set)
    vertices, joints = _load_pairs(args.pairs)
    if joints.ndim != 3 or joints.shape[1] != js.num_joints:
        raise ConfigError(f"{args.pairs}: joints have shape {joints.shape} but joint set "
                          f"{js.name} has {js.num_joints} joints")
    weights, report = fit_regressor(vertices, joints, k=args.k, candidates=args.candidates,
                                    names=js.names)
    out = write_dense_regressor(args.output, weights, args.joint_set, report,
                                args.description)
    print(format_report(report))
    print(f"wrote {out} and {out.with_suffix('.yaml')}", file=sys.stdout)
    return 0
