"""The synthetic template surface: capsule-like tubes of vertex rings around the skeleton.

Each body part is a chain of rings along a polyline (``_Chain``); rings are allocated so
the whole mesh has exactly the real model's vertex count, meshed into triangles, and every
vertex gets a skinning blend between the bones of its segment.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from .curves import smoothstep
from .rest_pose import MIRROR, finger_layout, neutral_joints


@dataclass(frozen=True)
class _Chain:
    """A tube of vertex rings along a polyline; one closed surface of the body.

    nodes: (N, 3) m polyline; radii: (N, 2) m ring half-axes along the ring's u and w
    directions; owners: (N-1,) bone (named by its proximal joint) owning each segment;
    joints: (N,) joint names centred on each node (their regressor ring); density: relative
    vertex density; mirror: a left-side part that is also emitted mirrored as the right side;
    tag: "torso" / "head" for the parts that get extra skinning rules, else "".
    """

    nodes: np.ndarray
    radii: np.ndarray
    owners: tuple[str, ...]
    joints: tuple[tuple[str, ...], ...]
    density: float = 1.0
    mirror: bool = False
    tag: str = ""


def _chain(rows: list[tuple], density: float = 1.0, mirror: bool = False,
           tag: str = "") -> _Chain:
    """Build a _Chain from rows (point (3,), (r_u, r_w), owner of next segment, joints)."""
    return _Chain(
        nodes=np.array([r[0] for r in rows], dtype=np.float64),
        radii=np.array([r[1] for r in rows], dtype=np.float64),
        owners=tuple(r[2] for r in rows[:-1]),
        joints=tuple(tuple(r[3]) for r in rows),
        density=density, mirror=mirror, tag=tag,
    )


def _torso_chain(j: dict) -> _Chain:
    """Trunk and neck, from the crotch up into the head (radii: half width x, half depth z)."""
    y = lambda v: np.array([0.0, v, 0.0])  # noqa: E731 - local shorthand for axis points
    return _chain([
        (y(-0.43), (0.09, 0.075), "pelvis", ()),
        (y(-0.36), (0.15, 0.10), "pelvis", ()),
        (j["pelvis"], (0.155, 0.105), "pelvis", ("pelvis",)),
        (j["spine1"], (0.14, 0.095), "spine1", ("spine1",)),
        (j["spine2"], (0.14, 0.10), "spine2", ("spine2",)),
        (j["spine3"], (0.15, 0.105), "spine3", ("spine3",)),
        (y(0.20), (0.165, 0.10), "spine3", ()),
        (y(0.255), (0.10, 0.07), "spine3", ()),
        (j["neck"], (0.055, 0.055), "neck", ("neck",)),
        (j["head"], (0.05, 0.05), "head", ("head",)),
        (y(0.39), (0.04, 0.04), None, ()),
    ], tag="torso")


def _head_chain(density: float) -> _Chain:
    """Ellipsoidal head blob, y 0.32..0.53; its ring at y = 0.37 regresses the SMPL-X jaw."""
    centre, half = np.array([0.0, 0.425, 0.015]), 0.105
    rows = []
    for level in (0.322, 0.335, 0.37, 0.40, 0.44, 0.47, 0.50, 0.52, 0.528):
        f = max(np.sqrt(max(1.0 - ((level - centre[1]) / half) ** 2, 0.0)), 0.12)
        rows.append((np.array([0.0, level, centre[2]]), (0.078 * f, 0.098 * f), "head",
                     ("jaw",) if level == 0.37 else ()))
    return _chain(rows, density=density, tag="head")


def _leg_chains(j: dict) -> list[_Chain]:
    """Left thigh-shin tube (hip to below the ankle) and the foot, heel to toe (along +z)."""
    leg = _chain([
        (np.array([0.08, -0.235, 0.0]), (0.075, 0.075), "pelvis", ()),
        (j["left_hip"], (0.085, 0.085), "left_hip", ("left_hip",)),
        (np.array([0.093, -0.50, 0.005]), (0.065, 0.065), "left_hip", ()),
        (j["left_knee"], (0.05, 0.05), "left_knee", ("left_knee",)),
        (np.array([0.097, -0.82, -0.01]), (0.052, 0.055), "left_knee", ()),
        (j["left_ankle"], (0.033, 0.035), "left_ankle", ("left_ankle",)),
        (np.array([0.09, -1.135, -0.03]), (0.025, 0.028), None, ()),
    ], mirror=True)
    foot = _chain([
        (np.array([0.09, -1.14, -0.075]), (0.03, 0.025), "left_ankle", ()),
        (np.array([0.092, -1.135, -0.03]), (0.038, 0.04), "left_ankle", ()),
        (np.array([0.10, -1.145, 0.04]), (0.045, 0.032), "left_ankle", ()),
        (j["left_foot"], (0.043, 0.022), "left_foot", ("left_foot",)),
        (np.array([0.11, -1.158, 0.16]), (0.03, 0.016), None, ()),
    ], density=1.2, mirror=True)
    return [leg, foot]


def _arm_chain(j: dict) -> _Chain:
    """Left collar, upper arm, forearm and palm (radii: half height y, half depth z)."""
    return _chain([
        (np.array([0.03, 0.20, 0.0]), (0.05, 0.05), "spine3", ()),
        (j["left_collar"], (0.055, 0.055), "left_collar", ("left_collar",)),
        (j["left_shoulder"], (0.055, 0.05), "left_shoulder", ("left_shoulder",)),
        (np.array([0.31, 0.22, -0.005]), (0.045, 0.045), "left_shoulder", ()),
        (j["left_elbow"], (0.037, 0.037), "left_elbow", ("left_elbow",)),
        (np.array([0.55, 0.215, -0.005]), (0.034, 0.032), "left_elbow", ()),
        (j["left_wrist"], (0.022, 0.03), "left_wrist", ("left_wrist",)),
        (np.array([0.755, 0.213, 0.0]), (0.014, 0.045), None, ()),
    ], mirror=True)


def _finger_chains(j: dict, density: float) -> list[_Chain]:
    """Five left fingers: from inside the palm through the 3 joints to the tip."""
    chains = []
    for finger, (_, step) in finger_layout().items():
        names = [f"left_{finger}{i}" for i in (1, 2, 3)]
        step = np.asarray(step)
        r = 0.011 if finger == "thumb" else 0.009
        rows = [(j[names[0]] - 0.5 * step, (r, r), "left_wrist", ())]
        for i, name in enumerate(names):
            extra = ("left_hand",) if name == "left_middle1" else ()
            rows.append((j[name], (r * (1 - 0.08 * i),) * 2, name, (name,) + extra))
        rows.append((j[names[2]] + 0.8 * step, (0.6 * r, 0.6 * r), None, ()))
        chains.append(_chain(rows, density=density, mirror=True))
    return chains


def _eye_chain(j: dict) -> _Chain:
    """Small left eyeball along +z inside the head (SMPL-X only)."""
    c, dz = j["left_eye"], np.array([0.0, 0.0, 0.012])
    return _chain([
        (c - dz, (0.005, 0.005), "left_eye", ()),
        (c, (0.012, 0.012), "left_eye", ("left_eye",)),
        (c + dz, (0.005, 0.005), None, ()),
    ], density=1.5, mirror=True)


def _body_chains(with_face: bool) -> list[_Chain]:
    """All surface parts of the neutral body; SMPL-X's template adds eyes and a denser face."""
    j = neutral_joints()
    chains = [_torso_chain(j), _head_chain(1.6 if with_face else 1.3)]
    chains += _leg_chains(j) + [_arm_chain(j)] + _finger_chains(j, 2.2 if with_face else 1.8)
    if with_face:
        chains.append(_eye_chain(j))
    return chains


# --------------------------------------------------------------------------- rings and mesh


@dataclass
class _Rings:
    """Ring layout of one chain: R rings with centre (R,3), frame u,w (R,3), half-axes
    (R,2) m, arc length s (R,) m, node index (R,) or -1, and vertex count n (R,)."""

    centre: np.ndarray
    u: np.ndarray
    w: np.ndarray
    radii: np.ndarray
    s: np.ndarray
    node: np.ndarray
    n: np.ndarray


def _perimeter(radii: np.ndarray) -> np.ndarray:
    """Approximate ellipse perimeters (R,) m from half-axes (R, 2) (Ramanujan)."""
    a, b = radii[:, 0], radii[:, 1]
    return np.pi * (3 * (a + b) - np.sqrt((3 * a + b) * (a + 3 * b)))


def _ring_samples(seg_len: np.ndarray, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """Segment index (R,) and fraction (R,) along it of every ring; t = 0 rings sit on nodes,
    and the last ring on the last node (segment index N-1)."""
    idx: list[int] = []
    frac: list[float] = []
    for i, length in enumerate(seg_len):
        m = max(1, int(np.ceil(length / spacing)))
        idx += [i] * m
        frac += [k / m for k in range(m)]
    return np.array(idx + [len(seg_len)]), np.array(frac + [0.0])


def _ring_layout(chain: _Chain, h: float) -> _Rings:
    """Rings every <= h/density metres along the chain, one exactly on every node."""
    nodes, spacing = chain.nodes, h / chain.density
    seg = np.diff(nodes, axis=0)
    seg_len = np.linalg.norm(seg, axis=1)
    seg_dir = seg / seg_len[:, None]
    idx, t = _ring_samples(seg_len, spacing)
    nxt = np.minimum(idx + 1, len(nodes) - 1)
    lerp = lambda x: x[idx] + t[:, None] * (x[nxt] - x[idx])  # noqa: E731 - (R, ...) along
    # rings on nodes bisect the adjoining segments' directions
    d = np.where((t == 0)[:, None], seg_dir[np.maximum(idx - 1, 0)], 0.0)
    d = d + seg_dir[np.minimum(idx, len(seg) - 1)]
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    # the ring frame leans to the front (+z) unless the chain itself runs front-back (feet)
    overall = nodes[-1] - nodes[0]
    front = abs(overall[2]) > 0.7 * np.linalg.norm(overall)
    u = np.cross(np.array([0.0, 1.0, 0.0]) if front else np.array([0.0, 0.0, 1.0]), d)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    radii = lerp(chain.radii)
    s_nodes = np.concatenate([[0.0], np.cumsum(seg_len)])
    n = np.maximum(8, np.round(_perimeter(radii) / spacing)).astype(np.int64)
    return _Rings(lerp(nodes), u, np.cross(d, u), radii, lerp(s_nodes[:, None])[:, 0],
                  np.where(t == 0, idx, -1), n)


def _count(layouts: list[_Rings], chains: list[_Chain]) -> int:
    """Total vertices: ring vertices plus two poles per chain, doubled for mirrored parts."""
    pairs = zip(layouts, chains, strict=True)
    return sum((int(r.n.sum()) + 2) * (2 if c.mirror else 1) for r, c in pairs)


def _allocate(chains: list[_Chain], num_vertices: int) -> list[_Rings]:
    """Ring layouts whose vertex total is exactly `num_vertices`.

    Bisects the ring spacing for the largest total not above the target, then tops up by
    adding one vertex to the coarsest rings (two on mirrored parts, to keep symmetry)."""
    lo, hi = 1e-3, 0.2
    if _count([_ring_layout(c, lo) for c in chains], chains) <= num_vertices:
        raise ValueError(f"cannot reach {num_vertices} vertices")
    for _ in range(40):
        mid = np.sqrt(lo * hi)
        if _count([_ring_layout(c, mid) for c in chains], chains) > num_vertices:
            lo = mid
        else:
            hi = mid
    layouts = [_ring_layout(c, hi) for c in chains]
    deficit = num_vertices - _count(layouts, chains)
    coarse = sorted(((-_perimeter(r.radii)[k] / r.n[k], ci, k)
                     for ci, r in enumerate(layouts) for k in range(len(r.n))))
    while deficit > 0:
        for _, ci, k in coarse:
            cost = 2 if chains[ci].mirror else 1
            if cost <= deficit:
                layouts[ci].n[k] += 1
                deficit -= cost
    return layouts


def _strip(a: np.ndarray, b: np.ndarray) -> list[tuple[int, int, int]]:
    """Triangles joining ring a (na,) to the next ring b (nb,), any counts, outward-facing.

    Walks both rings by angle, always advancing the ring whose next vertex comes first."""
    na, nb, i, j, tris = len(a), len(b), 0, 0, []
    while i < na or j < nb:
        if j == nb or (i < na and (i + 1) * nb <= (j + 1) * na):
            tris.append((a[i], a[(i + 1) % na], b[j % nb]))
            i += 1
        else:
            tris.append((a[i % na], b[(j + 1) % nb], b[j]))
            j += 1
    return tris


def _chain_mesh(rings: _Rings) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[np.ndarray]]:
    """Vertices (n,3), ring centre per vertex (n,3), faces (f,3) and ring index lists.

    Vertex order: start pole, rings in order, end pole. Poles cap the tube slightly beyond
    the end rings so the ends are closed."""
    verts, centres, ring_idx, start = [], [], [], 1
    for k in range(len(rings.n)):
        theta = 2 * np.pi * np.arange(rings.n[k]) / rings.n[k]
        ring = (rings.centre[k] + np.outer(rings.radii[k, 0] * np.cos(theta), rings.u[k])
                + np.outer(rings.radii[k, 1] * np.sin(theta), rings.w[k]))
        verts.append(ring)
        centres.append(np.repeat(rings.centre[k][None], rings.n[k], axis=0))
        ring_idx.append(np.arange(start, start + rings.n[k]))
        start += rings.n[k]
    d0 = np.cross(rings.u[0], rings.w[0])
    d1 = np.cross(rings.u[-1], rings.w[-1])
    p0 = rings.centre[0] - d0 * 0.35 * rings.radii[0].mean()
    p1 = rings.centre[-1] + d1 * 0.35 * rings.radii[-1].mean()
    v = np.concatenate([p0[None]] + verts + [p1[None]])
    c = np.concatenate([rings.centre[:1]] + centres + [rings.centre[-1:]])
    tris = []
    first, last = ring_idx[0], ring_idx[-1]
    tris += [(0, first[(k + 1) % len(first)], first[k]) for k in range(len(first))]
    for a, b in zip(ring_idx[:-1], ring_idx[1:], strict=True):
        tris += _strip(a, b)
    end = len(v) - 1
    tris += [(last[k], last[(k + 1) % len(last)], end) for k in range(len(last))]
    return v, c, np.array(tris, dtype=np.int64), ring_idx


# --------------------------------------------------------------------------- skinning blend


def _ring_blend(chain: _Chain, s: np.ndarray) -> tuple[list[str], list[str], np.ndarray]:
    """Per ring (R,): proximal owner, distal owner and the distal weight in [0, 1].

    Owners change at joint nodes; around each change the weight ramps over a window of
    +-4 cm (less on short bones, so at most two bones ever mix)."""
    s_nodes = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(chain.nodes, axis=0),
                                                               axis=1))])
    cuts = [i for i in range(1, len(chain.owners)) if chain.owners[i] != chain.owners[i - 1]]
    edges = [0.0] + [s_nodes[i] for i in cuts] + [s_nodes[-1]]
    seg = np.clip(np.searchsorted(s_nodes, s, side="right") - 1, 0, len(chain.owners) - 1)
    own_a = [chain.owners[k] for k in seg]
    own_b = list(own_a)
    t = np.zeros(len(s))
    for c, i in enumerate(cuts):
        hw = min(0.04, 0.4 * (edges[c + 1] - edges[c]), 0.4 * (edges[c + 2] - edges[c + 1]))
        near = np.abs(s - s_nodes[i]) < hw
        for r in np.flatnonzero(near):
            own_a[r], own_b[r] = chain.owners[i - 1], chain.owners[i]
        t[near] = smoothstep((s[near] - s_nodes[i] + hw) / (2 * hw))
    return own_a, own_b, t


# --------------------------------------------------------------------------- template


@dataclass(frozen=True)
class Template:
    """Neutral-build surface: verts (V,3) m, ring centre per vertex (V,3), faces (F,3),
    skinning blend per vertex (owner names a/b, distal weight t (V,)), regressor rings
    {joint name: vertex ids}, the vertex ids of the head blob and the trunk, and the local
    part thickness (V,) m (mean radius of the vertex's ring; the end ring's for a pole)."""

    verts: np.ndarray
    centres: np.ndarray
    faces: np.ndarray
    own_a: tuple[str, ...]
    own_b: tuple[str, ...]
    t: np.ndarray
    rings: dict
    head: np.ndarray
    torso: np.ndarray
    thick: np.ndarray


def _swap_side(name: str) -> str:
    """left_* <-> right_*; other names unchanged."""
    if name.startswith("left_"):
        return "right_" + name[5:]
    if name.startswith("right_"):
        return "left_" + name[6:]
    return name


@dataclass
class _Part:
    """One emitted surface part with local vertex ids; fields as in Template."""

    verts: np.ndarray
    centres: np.ndarray
    faces: np.ndarray
    own_a: list[str]
    own_b: list[str]
    t: np.ndarray
    thick: np.ndarray
    rings: dict
    tag: str


def _part(chain: _Chain, lay: _Rings) -> _Part:
    """Mesh a chain and spread its per-ring data (blend, thickness) onto its vertices."""
    v, c, f, ring_idx = _chain_mesh(lay)
    a, b, t = _ring_blend(chain, lay.s)
    # ring of each vertex: the poles take their neighbouring end ring's values
    ring_of = np.concatenate([[0], np.repeat(np.arange(len(lay.n)), lay.n), [len(lay.n) - 1]])
    rings = {j: ring_idx[r] for r, node in enumerate(lay.node) if node >= 0
             for j in chain.joints[node]}
    return _Part(v, c, f, [a[r] for r in ring_of], [b[r] for r in ring_of], t[ring_of],
                 lay.radii.mean(axis=1)[ring_of], rings, chain.tag)


def _mirrored(p: _Part) -> _Part:
    """The right-side twin of a left part: x negated, names swapped, faces re-wound."""
    return _Part(p.verts * MIRROR, p.centres * MIRROR, p.faces[:, [0, 2, 1]],
                 [_swap_side(n) for n in p.own_a], [_swap_side(n) for n in p.own_b], p.t,
                 p.thick, {_swap_side(j): ids for j, ids in p.rings.items()}, p.tag)


@functools.lru_cache(maxsize=2)
def template(num_vertices: int, with_face: bool) -> Template:
    """Build (once per layout) the neutral template mesh with exactly `num_vertices`."""
    chains = _body_chains(with_face)
    parts: list[_Part] = []
    for chain, lay in zip(chains, _allocate(chains, num_vertices), strict=True):
        parts.append(_part(chain, lay))
        if chain.mirror:
            parts.append(_mirrored(parts[-1]))
    starts = np.cumsum([0] + [len(p.verts) for p in parts])
    assert starts[-1] == num_vertices, (starts[-1], num_vertices)
    ids = {p.tag: np.arange(len(p.verts)) + o
           for p, o in zip(parts, starts, strict=False) if p.tag}
    return Template(
        verts=np.concatenate([p.verts for p in parts]),
        centres=np.concatenate([p.centres for p in parts]),
        faces=np.concatenate([p.faces + o for p, o in zip(parts, starts, strict=False)]),
        own_a=tuple(n for p in parts for n in p.own_a),
        own_b=tuple(n for p in parts for n in p.own_b),
        t=np.concatenate([p.t for p in parts]),
        rings={j: r + o for p, o in zip(parts, starts, strict=False) for j, r in p.rings.items()},
        head=ids["head"], torso=ids["torso"],
        thick=np.concatenate([p.thick for p in parts]),
    )
