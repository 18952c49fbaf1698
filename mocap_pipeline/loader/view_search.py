"""The in_view rule for a whole batch: ``view_rules.in_view_window`` of every window.

Same draws, same decisions: each window takes the first candidate in (attempt, floor
point) order whose placement keeps every joint visible, else the one with the largest
worst slack; only how it gets there differs:

- Screening. For one camera and yaw the camera-frame joints of a candidate are
  ``Q + d``: ``Q = R Rz(yaw) (X - pivot)`` does not depend on the floor point, ``d = R
  (target, 0) + t`` does not depend on the joint. Each image bound is linear in the
  point (``RigTensors.screen_w``), so a bound holds for every point exactly when the
  least of ``Q``'s values holds with ``d``'s added: 5 minima per (window, attempt) over
  the coarse frames' joints, 2 over every frame's root depth, and every floor point is
  then 7 sums. Passing is necessary for fitting (the coarse frames are some of the
  frames, the pinhole bounds part of ``Camera.visible``) and the least of the 7 sums is
  ``view_rules.worst_slack``.
- Attempts are screened in blocks (``SCREEN_ENDS``): the first for every window, the
  next ones only for the windows without a screened candidate yet. Then one full check
  (``view_project``) projects every window at once, straight into the batch's outputs:
  with its first screened candidate, or (none in any attempt) with its fallback.
- A window that fails its full check (rare: screening saw 8 frames, the check sees all
  and the lens) screens all its attempts again and tries its next screened candidates,
  several per window and round (``ROUND_PAIRS``), until one fits or none is left.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from .view_project import Projected, project
from .view_rules import ViewRule, spread
from .view_tensors import BatchViews, Draws, RigTensors, Scratch

#: where blocks of screened attempts end: every window screens the first block's, the
#: windows without a screened candidate the next block's, ... (on the bench corpus 89 %
#: of windows have one in their first attempt, 97 % in their first four)
SCREEN_ENDS = (1, 4)
#: (window, candidate) pairs a round of retries projects at most: few windows try
#: several candidates each (a round costs torch's per-call time more than arithmetic)
ROUND_PAIRS = 64


@dataclass
class Picks:
    """One candidate per window: camera (n,) int64, yaw (n,) rad float64, target (n, 2)
    m floor point of the pivot (compute dtype)."""

    cam: torch.Tensor
    yaw: torch.Tensor
    target: torch.Tensor

    def put(self, rows: torch.Tensor, other: Picks) -> None:
        """Rows ``rows`` take ``other``'s picks (one per row)."""
        self.cam[rows], self.yaw[rows], self.target[rows] = other.cam, other.yaw, other.target

    def take(self, rows: torch.Tensor) -> Picks:
        return Picks(self.cam[rows], self.yaw[rows], self.target[rows])


@dataclass
class Candidates:
    """The candidates of n windows in attempts first .. first + a - 1, K floor points
    each: cam (n, a) int64, yaw (n, a) rad float64, target (n, a, K, 2) m, screened
    (n, a * K) bool and worst (n, a * K) worst slack m, in (attempt, point) order."""

    cam: torch.Tensor
    yaw: torch.Tensor
    target: torch.Tensor
    screened: torch.Tensor
    worst: torch.Tensor

    def at(self, local: torch.Tensor, flat: torch.Tensor) -> Picks:
        """Candidate ``flat`` (in (attempt, point) order) of rows ``local``."""
        k = self.target.shape[2]
        attempt, point = flat // k, flat % k
        return Picks(self.cam[local, attempt], self.yaw[local, attempt],
                     self.target[local, attempt, point])


class Windows:
    """The batch's windows as the search sees them: world (3, B, K) planes (K = M * J),
    roots (3, B, M) every frame's root, pivot (2, B) m (the middle of each root path's
    x-y bounding box), and relative to the pivot (z as it is) points (3, B, P), the
    coarse frames' joints, and roots_rel (3, B, M)."""

    def __init__(self, world: torch.Tensor, roots: torch.Tensor, rule: ViewRule) -> None:
        _, b, m, j = world.shape
        self.m, self.j = m, j
        self.world, self.roots = world.reshape(3, b, m * j), roots
        self.pivot = (roots[:2].amin(2) + roots[:2].amax(2)) / 2
        shift = torch.nn.functional.pad(self.pivot, (0, 0, 0, 1))[:, :, None]  # z: 0
        coarse = torch.as_tensor(spread(m, rule.coarse_frames), device=world.device)
        self.points = world.index_select(2, coarse).reshape(3, b, -1) - shift
        self.roots_rel = roots - shift

    def affine(self, picks: Picks, rows: torch.Tensor | None, rig: RigTensors
               ) -> tuple[torch.Tensor, torch.Tensor]:
        """(A (n, 3, 3), b (n, 3)) in the compute dtype: camera-frame joints ``A X + b`` of
        windows ``rows`` (None: all) placed as ``picks`` says."""
        R = rig.R[picks.cam]
        c, s = torch.cos(picks.yaw).to(R.dtype), torch.sin(picks.yaw).to(R.dtype)
        A = torch.stack([R[..., 0] * c[:, None] + R[..., 1] * s[:, None],
                         R[..., 1] * c[:, None] - R[..., 0] * s[:, None], R[..., 2]], -1)
        offset = self.offset(picks, rows)
        return A, torch.einsum("nij,nj->ni", R, offset) + rig.t[picks.cam]

    def offset(self, picks: Picks, rows: torch.Tensor | None) -> torch.Tensor:
        """(n, 3) m: the floor translation after the turn, ``target - Rz pivot`` (z = 0)."""
        c = torch.cos(picks.yaw).to(picks.target.dtype)
        s = torch.sin(picks.yaw).to(picks.target.dtype)
        px, py = self.pivot if rows is None else self.pivot[:, rows]
        return torch.stack([picks.target[:, 0] - (c * px - s * py),
                            picks.target[:, 1] - (s * px + c * py), torch.zeros_like(px)], -1)


def screen(win: Windows, rows: torch.Tensor | None, first: int, stop: int, draws: Draws,
           rig: RigTensors, rule: ViewRule) -> Candidates:
    """The candidates of attempts [first, stop) of windows ``rows`` (None: all),
    screened (see the module docstring)."""
    every = rows is None
    n = win.world.shape[1] if every else len(rows)
    a, per = stop - first, rule.streams_per_attempt
    u = draws.uniform(np.arange(n) if every else rows.cpu().numpy(), first * per, a * per)
    u = torch.from_numpy(u).to(win.world.device).view(n, a, per)
    cam = (u[..., 0] * rig.count).long().clamp_(max=rig.count - 1)
    yaw = u[..., 1] * (2 * math.pi) - math.pi                           # float64
    dtype = rig.R.dtype
    c = torch.cos(yaw).to(dtype)[..., None]
    s = torch.sin(yaw).to(dtype)[..., None]
    # the functionals turned by the yaw: g . Rz q = (gx c + gy s) qx + (gy c - gx s) qy + ...
    g = rig.screen_w[cam]                                               # (n, a, 8, 3)
    gx, gy, gz = g[..., 0], g[..., 1], g[..., 2]
    wx = torch.addcmul(gx * c, gy, s)
    wy = torch.addcmul(gy * c, gx, s, value=-1.0)
    points = win.points if every else win.points[:, rows]
    roots = win.roots_rel if every else win.roots_rel[:, rows]
    least = _values(wx[:, :, :5], wy[:, :, :5], gz[:, :, :5], points).amin(-1)  # (n, a, 5)
    # every frame's root: depth and (the region rule) the turned x and y, least and largest
    f = 3 if rule.floor == "region" else 1
    values = _values(wx[:, :, 5:5 + f], wy[:, :, 5:5 + f], gz[:, :, 5:5 + f], roots)
    root_lo, root_hi = values.amin(-1), values.amax(-1)                 # (n, a, f)
    draw = u[..., 2:].reshape(n, a, rule.candidates, 2).to(dtype)
    target, feasible = _targets(draw, cam, root_lo, root_hi, rig, rule)
    # the 7 sums: the least values + the floor point's (tx, ty) in each functional
    d = rig.screen_d[cam]                                               # (n, a, 3, 7)
    near, (depth_lo, depth_hi) = rule.near_m, rule.root_depth_m
    rule_terms = torch.tensor([-near, 0, 0, 0, 0, -depth_lo, depth_hi], dtype=dtype,
                              device=d.device)
    base = torch.cat([least, root_lo[..., :1], -root_hi[..., :1]], -1).add_(d[:, :, 2])
    base.add_(rule_terms)
    slacks = torch.addcmul(base[:, :, None], target[..., :1], d[:, :, None, 0])
    slacks.addcmul_(target[..., 1:], d[:, :, None, 1])                  # (n, a, K, 7)
    worst = slacks.amin(-1)
    screened = (worst >= 0) & (slacks[..., 0] > 0) & feasible[..., None]
    return Candidates(cam, yaw, target, screened.view(n, -1), worst.view(n, -1))


def _values(wx: torch.Tensor, wy: torch.Tensor, wz: torch.Tensor, points: torch.Tensor
            ) -> torch.Tensor:
    """(n, a, F, P): ``w . p`` for weights wx, wy, wz (n, a, F) and the points p (3, n,
    P) of each window (written out: faster than a (3 x P) matmul)."""
    values = points[0, :, None, None] * wx[..., None]
    values.addcmul_(points[1, :, None, None], wy[..., None])
    return values.addcmul_(points[2, :, None, None], wz[..., None])


def _targets(draw: torch.Tensor, cam: torch.Tensor, root_lo: torch.Tensor,
             root_hi: torch.Tensor, rig: RigTensors, rule: ViewRule
             ) -> tuple[torch.Tensor, torch.Tensor]:
    """(floor points (n, a, K, 2) m, feasible (n, a) bool) from draws (n, a, K, 2) in
    [0, 1): ``view_rules.region_points`` (root_lo / root_hi [..., 1:3]: the turned root
    path's least and largest x, y relative to the pivot) or ``view_points``."""
    if rule.floor == "region":
        slack = rule.root_slack_m
        lo = torch.maximum(rig.region_lo, rig.region_lo - slack - root_lo[..., 1:])
        hi = torch.minimum(rig.region_hi, rig.region_hi + slack - root_hi[..., 1:])
        return lo[:, :, None] + draw * (hi - lo)[:, :, None], (lo <= hi).all(-1)
    near, far = rule.root_depth_m
    distance = near + (far - near) * draw[..., 0]
    angle = rig.heading[cam][..., None] + rig.half_fov[cam][..., None] * (2 * draw[..., 1] - 1)
    target = rig.centre_xy[cam][:, :, None] + distance[..., None] * torch.stack(
        [torch.cos(angle), torch.sin(angle)], -1)
    return target, torch.ones(cam.shape, dtype=torch.bool, device=cam.device)


class _Search:
    """The in_view search state of B windows: each one's pick (a screened candidate, or
    the fallback), whether it was placed, and the batch's outputs."""

    def __init__(self, world: torch.Tensor, roots: torch.Tensor, rig: RigTensors,
                 draws: Draws, rule: ViewRule, scratch: Scratch | None) -> None:
        _, b, m, j = world.shape
        dev, dtype = world.device, world.dtype
        self.win, self.rig, self.draws, self.rule, self.scratch = \
            Windows(world, roots, rule), rig, draws, rule, scratch
        self.pick = Picks(torch.zeros(b, dtype=torch.int64, device=dev),
                          torch.zeros(b, dtype=torch.float64, device=dev),
                          torch.zeros(b, 2, dtype=dtype, device=dev))
        self.best = Picks(*(t.clone() for t in vars(self.pick).values()))
        self.best_worst = torch.full((b,), -math.inf, dtype=dtype, device=dev)
        self.found = torch.zeros(b, dtype=torch.bool, device=dev)     # a screened pick
        self.tried = torch.zeros(b, dtype=torch.int64, device=dev)    # its flat index
        self.placed = torch.zeros(b, dtype=torch.bool, device=dev)
        self.out = Projected.empty(b, m * j, m, world, scratch)

    def screen(self, rows: torch.Tensor, first: int, stop: int) -> Candidates:
        """Attempts [first, stop) of windows ``rows``; their fallbacks kept up to date
        (the first candidate with the largest worst slack: strictly larger replaces)."""
        every = first == 0 and len(rows) == len(self.placed)
        cand = screen(self.win, None if every else rows, first, stop, self.draws, self.rig,
                      self.rule)
        worst, where = cand.worst.max(1)
        better = torch.nonzero(worst > self.best_worst[rows]).flatten()
        self.best.put(rows[better], cand.at(better, where[better]))
        self.best_worst[rows[better]] = worst[better]
        return cand

    def first_picks(self) -> None:
        """Each window's first screened candidate, screening block after block only the
        windows without one yet; windows with none take their fallback."""
        rows = torch.arange(len(self.placed), device=self.placed.device)
        ends = [e for e in SCREEN_ENDS if e < self.rule.attempts] + [self.rule.attempts]
        k = self.rule.candidates
        for first, stop in zip([0, *ends[:-1]], ends, strict=True):
            cand = self.screen(rows, first, stop)
            has = cand.screened.any(1)
            flat = cand.screened.to(torch.uint8).argmax(1)              # the first one
            local = torch.nonzero(has).flatten()
            chosen = rows[local]
            self.pick.put(chosen, cand.at(local, flat[local]))
            self.found[chosen] = True
            self.tried[chosen] = first * k + flat[local]
            rows = rows[~has]
            if not len(rows):
                break
        self.pick.put(rows, self.best.take(rows))

    def project_all(self) -> None:
        """Every window with its pick, straight into the outputs; placed: the screened
        picks that pass the full check."""
        A, b = self.win.affine(self.pick, None, self.rig)
        fits = project(self.win.world, self.win.roots, A, b, self.pick.cam, self.rig,
                       self.out, check=self.rule, scratch=self.scratch)
        self.placed = fits & self.found

    def retry(self, rows: torch.Tensor) -> None:
        """Windows ``rows`` failed the full check with their first screened candidate:
        all their attempts screened again, then rounds of full checks of their next
        candidates (several per window: ``ROUND_PAIRS``) until one fits or none is left
        (then the fallback)."""
        cand = self.screen(rows, 0, self.rule.attempts)
        local = torch.arange(len(rows), device=rows.device)
        screened = cand.screened.clone()
        screened[local, self.tried[rows]] = False
        while True:
            left = screened.sum(1)
            pending = int((left > 0).sum())
            if not pending:
                break
            per = max(1, ROUND_PAIRS // pending)
            pick = screened & (screened.cumsum(1) <= per)
            pair_row, pair_flat = torch.nonzero(pick, as_tuple=True)   # row by row, in order
            fits = self._project(rows[pair_row], cand.at(pair_row, pair_flat), check=True)
            hit = torch.nonzero(fits).flatten()
            first = torch.ones(len(hit), dtype=torch.bool, device=hit.device)
            first[1:] = pair_row[hit[1:]] != pair_row[hit[:-1]]
            win = hit[first]                                     # each row's first fit
            self._keep(rows[pair_row[win]], win, cand.at(pair_row[win], pair_flat[win]))
            screened[pair_row, pair_flat] = False
            screened[pair_row[win]] = False
        rest = rows[~self.placed[rows]]
        if len(rest):
            fallback = self.best.take(rest)
            self._project(rest, fallback, check=False)
            self._keep(rest, torch.arange(len(rest), device=rest.device), fallback,
                       placed=False)

    def _project(self, rows: torch.Tensor, picks: Picks, check: bool) -> torch.Tensor | None:
        """Windows ``rows`` (repeats allowed) placed as ``picks``, into the work buffers
        ``part_*``; the full check's result when ``check``."""
        A, b = self.win.affine(picks, rows, self.rig)
        self.part = Projected.empty(len(rows), self.win.world.shape[2], self.win.m,
                                    self.win.world, self.scratch, "part")
        return project(self.win.world.index_select(1, rows),
                       self.win.roots.index_select(1, rows), A, b, picks.cam, self.rig,
                       self.part, check=self.rule if check else None, scratch=self.scratch)

    def _keep(self, rows: torch.Tensor, which: torch.Tensor, picks: Picks,
              placed: bool = True) -> None:
        """Windows ``rows`` take projections ``which`` of the work buffers, as ``picks``."""
        self.pick.put(rows, picks)
        self.placed[rows] = placed
        for mine, part in zip(vars(self.out).values(), vars(self.part).values(), strict=True):
            mine.index_copy_(1, rows, part.index_select(1, which))

    def views(self) -> BatchViews:
        m, j = self.win.m, self.win.j
        b = len(self.placed)
        return BatchViews(self.pick.cam, self.pick.yaw,
                          self.win.offset(self.pick, None).to(torch.float64), self.placed,
                          self.out.cam.view(3, b, m, j), self.out.lens.view(2, b, m, j),
                          self.out.root, self.rig.f_norm[self.pick.cam],
                          self.rig.c_norm[self.pick.cam])


def in_view_batch(world: torch.Tensor, roots: torch.Tensor, rig: RigTensors, draws: Draws,
                  rule: ViewRule, scratch: Scratch | None = None) -> BatchViews:
    """``view_rules.in_view_window`` of every window.

    Parameters
    ----------
    world : tensor (3, B, M, J), m, world x, y, z planes of the windows (float32 or
        float64, the compute dtype)
    roots : tensor (3, B, M), m, the root joint's planes (``world[..., root]``, contiguous)
    rig : RigTensors on their device, in their dtype (bounds made with ``rule.margin_px``)
    draws : Draws of the B windows; rule : ViewRule
    scratch : Scratch or None, work buffers to reuse
    """
    search = _Search(world, roots, rig, draws, rule, scratch)
    search.first_picks()
    search.project_all()
    failed = torch.nonzero(search.found & ~search.placed).flatten()
    if len(failed):
        search.retry(failed)
    return search.views()


__all__ = ["Candidates", "Picks", "Windows", "in_view_batch", "screen"]
