"""IMU clock offset and drift from the filter's own innovations, for short sessions.

On a short session the gyro-vs-optical rotation comparison (:mod:`._time_offset`) pins the offset
only to about 0.3 ms and a drift only to tens of ppm, while a fast stroke (5 m/s) turns 0.2 ms into
a millimetre. The filter sees far more: every pixel (or marker, pose) innovation of a moving
paddle depends on where the IMU-propagated state is at the frame's instant. So the forward filter
(gating nothing, no RTS gains, no blob relabelling) is run with the IMU times shifted uniformly by
a few candidate offsets, and the normalised innovations ``z² = ν² / (H P Hᵀ + r)`` (``r`` fixed
from the unshifted run, each capped at 25) are summed per time block. A parabola through each
block's costs gives that block's offset and its curvature; the line through the block offsets,
weighted by the curvatures, gives the offset at ``t_ref`` and the drift (true time = t + δ + k (t −
t_ref)).

Rounds of three runs (shifts 0, ±0.25 ms about the latest line, first about no correction; a
block's vertex beyond them is extrapolated up to ±0.5 ms): a round whose block offsets all lie
inside its shifts and whose line is within 0.05 ms of the round's centre is the answer (three
filter runs on a session whose clock the earlier estimates already put right); one whose offsets
lie inside is followed by a last round about its line; otherwise the next round is about its
line. A round about a line ``e`` from the answer is biased where the blocks' offsets differ from
its uniform shifts and the cost is not a parabola: by about 1 % of ``e`` on simulated sessions
(0.2 µs at 0.26 ms, 3 µs at 0.4 ms of drift), against a sigma of 10-20 µs. When a block's offset
lies beyond the extrapolation (drifts of tens to hundreds of ppm left by the earlier estimates), a
coarse scan finds the line first: uniform shifts of 0.5 ms steps, ±1 ms and then one step further on
a side while some block's cost still falls at that edge (at most ±6 ms), each block's offset at its
own minimum, the line through them (without blocks two steps off it); then fine rounds about it as
above. The capped costs saturate a millimetre or two from a block's offset and are flat or noisy
beyond, so a narrow scan cannot be followed down its slopes: on a 22.7 s session at −200 ppm the
blocks' offsets span 0.3 to 4.3 ms, coarse rounds of ±1 ms stopped at +19 ± 16 ppm, the scan finds
+202 ± 4 ppm (20 filter runs). The uncertainty is a delete-one-block jackknife of the line (at least
its curvature-based sigma).

Only a round's centre run preintegrates its own shifted IMU times; its side runs take the centre's
preintegration shifted to first order in time (:meth:`mocap.fusion.Propagation.time_shifted`: the
deltas' change at each interval's ends, about 1e-3 of that change left over at 0.25 ms on smooth
readings), which halves the timing's cost. Against side runs preintegrated in full the offset and
drift move by at most 0.015 sigma (0.003 typical) on 14 simulated sessions (four players, three rigs,
clock offsets and drifts up to ±200 ppm), with the same rounds.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from ._filter import MODELS, SharedPreintegration
from ._noise import matched_variances
from ._robust import jackknife_covariance


class _InnovationCost:
    """Per-block sums of the capped normalised innovations of the forward filter for shifted IMU times."""

    def __init__(self, ekf, t, gyro, accel, obs, kind, rig, init, block_s, cap=25.0, share=None, first_order=0.0):
        self.ekf = replace(ekf, gate_prob=1.0 - 1e-9)     # gate (nearly) nothing: the cost is smooth
        self.share = share          # the unshifted run's preintegration: kept for the caller's next run on ``t``
        self.first_order = first_order      # side runs this close to their round's centre: first order (s)
        self._centres = {}          # (d0, k) of a run -> its IMU times and its kept preintegration
        self.args = (gyro, accel, obs, kind, rig.paddle, rig.cameras, rig.gravity, init)
        self.t, self.cap = t, cap
        self.t_ref = 0.5 * (init.t + t[-1])
        rows = MODELS[kind].observation_times(obs)
        n_blocks = int(np.clip(round((t[-1] - init.t) / block_s), 4, 40))
        edges = np.linspace(init.t, t[-1], n_blocks + 1)
        self.block = np.clip(np.searchsorted(edges, rows, side="right") - 1, 0, n_blocks - 1)
        self.t_block = 0.5 * (edges[1:] + edges[:-1]) - self.t_ref
        self.r = None
        self.runs = 0
        self._seen = {}

    def __call__(self, d0, k, centre=None) -> np.ndarray:
        """Cost per block (B,) with the IMU times ``t + d0 + k (t − t_ref)`` (a shift run before is not
        run again); ``centre`` ``(d0, k)``: a run made before, whose preintegration a side run within
        ``first_order`` of it shifts to first order (:meth:`mocap.fusion.Propagation.time_shifted`)."""
        key = (float(d0), float(k))
        if key not in self._seen:
            self._seen[key] = self._run(*key, centre)
        return self._seen[key]

    def _run(self, d0, k, centre) -> np.ndarray:
        unshifted = d0 == 0.0 and k == 0.0
        side = self._side_run(d0, k, centre)
        if side is not None:
            t, share = side
        else:
            t = self.t if unshifted else self.t + d0 + k * (self.t - self.t_ref)
            share = self.share if unshifted else None
            if self.first_order > 0:            # kept for side runs about this one (the last centre only)
                share = share if share is not None else SharedPreintegration()
                self._centres = {(d0, k): (t, share)}
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):      # a bad shift may lose track
            fwd = self.ekf.run(t, *self.args, blobs=None, gains_until=0.0, share=share)
        self.runs += 1
        nu, hph = fwd.innov["nu"], fwd.innov["hph"]     # (N, C) or (N, M, C) (markers3d: per marker)
        if self.r is None:                                # the measurement variance of the first run, per component
            self.r = matched_variances(nu, hph, 1e-6)
        with np.errstate(invalid="ignore", divide="ignore"):
            z2 = np.minimum(np.nan_to_num(nu * nu / (hph + self.r), nan=0.0, posinf=self.cap), self.cap)
        return np.bincount(self.block, weights=z2.reshape(len(z2), -1).sum(axis=1), minlength=len(self.t_block))

    def _side_run(self, d0, k, centre):
        """``(t, share)`` of a side run from its centre's kept preintegration shifted by ``d0 − centre
        d0`` to first order (None: run it in full; the centre not run or not kept in one chunk, the
        shift too large or the drift different)."""
        if centre is None or centre[1] != k or not 0 < abs(d0 - centre[0]) <= self.first_order * (1 + 1e-9):
            return None
        t, share = self._centres.get((float(centre[0]), float(centre[1])), (None, None))
        init = self.args[-1]
        kept = share.kept.get(share.key(self.ekf, init)) if share is not None else None
        if kept is None or len(kept[3]) != 1:
            return None
        grid, qg, qa, ((c0, c1, prop),) = kept
        ends = grid.epochs[c0:c1 + 1]
        moved = prop.time_shifted(grid.gyro[ends], grid.accel[ends], d0 - centre[0])
        return t, SharedPreintegration(kept={share.key(self.ekf, init): (grid, qg, qa, [(c0, c1, moved)])})


def _vertices(shifts, costs, reach=None) -> tuple:
    """Per block (columns of ``costs`` (S, B) at ``shifts`` (S,)): the parabola vertex through the
    lowest grid point and its neighbours, clipped to the grid (``reach``: to ± ``reach`` about its
    centre), and the parabola's curvature (``c ≈ a (s − vertex)² + c₀``: ``a``; 0 where the cost is
    flat or concave)."""
    S, B = costs.shape
    i = np.clip(np.argmin(costs, axis=0), 1, S - 2)
    cols = np.arange(B)
    cm, c0, cp = costs[i - 1, cols], costs[i, cols], costs[i + 1, cols]
    h = shifts[1] - shifts[0]
    a = (cp + cm - 2 * c0) / (2 * h * h)
    with np.errstate(invalid="ignore", divide="ignore"):
        v = shifts[i] + np.where(a > 0, (cm - cp) / (4 * a * h), 0.0)
    centre = shifts[S // 2]
    v = np.clip(v, shifts[0], shifts[-1]) if reach is None else np.clip(v, centre - reach, centre + reach)
    return v, np.where(a > 0, a, 0.0)


def _line(tb, d, a, keep) -> np.ndarray:
    """Weighted line ``d ≈ x0 + x1 tb`` over the blocks ``keep`` (weights ``a``): (x0, x1)."""
    A = np.column_stack([np.ones(len(tb)), tb])[keep] * np.sqrt(a[keep])[:, None]
    return np.linalg.lstsq(A, d[keep] * np.sqrt(a[keep]), rcond=None)[0]


def _round(cost, x, shifts, reach=None) -> tuple:
    """One round: block costs for uniform shifts about the line ``x`` (d0, k); block offsets
    (absolute, on the line's scale; vertices beyond the shifts extrapolated up to ``reach``), curvatures,
    the cost at the line itself (B,) and the blocks whose offset lies inside the shifts."""
    mid = len(shifts) // 2
    centre = (x[0] + shifts[mid], x[1])
    cost(*centre)                               # first: the first round's ``r`` from the unshifted run
    costs = np.array([cost(x[0] + s, x[1], centre) for s in shifts])
    v, a = _vertices(shifts, costs, reach)
    d = x[0] + x[1] * cost.t_block + v
    return d, a, costs, (v >= shifts[0]) & (v <= shifts[-1])


def _cost_at(costs, h, s) -> np.ndarray:
    """Per block, the parabola through ``costs`` (3, B) at the shifts ``−h, 0, h`` evaluated at ``s`` (B,)."""
    cm, c0, cp = costs
    return c0 + (cp - cm) / (2 * h) * s + (cp + cm - 2 * c0) / (2 * h * h) * s * s


def _moved(cost, x_new, x) -> float:
    """Largest change (s) of the line over the blocks' times."""
    return float(np.max(np.abs((x_new - x) @ np.vstack([np.ones(len(cost.t_block)), cost.t_block]))))


def _line_sigmas(cost, d, a, keep) -> np.ndarray:
    """One-sigma (offset at ``t_ref``, drift) of the line: the delete-one-block jackknife, at least
    the curvature-based sigma (``cost ≈ Σ a (d − line)²``: 1σ at Δcost = 1)."""
    B = len(cost.t_block)
    jack = jackknife_covariance(lambda m: _line(cost.t_block, d, a, m & keep), B, B)
    A = np.column_stack([np.ones(B), cost.t_block])[keep]
    fisher = np.linalg.inv((A * a[keep][:, None]).T @ A)
    return np.sqrt(np.maximum(np.diag(jack), np.diag(fisher)))


def coarse_scan(cost, x, step, reach, max_shift, min_drop) -> tuple:
    """Coarse scan of the innovation timing: block costs for uniform shifts ``step · i`` about the
    line ``x``, ``i`` from ``−reach`` to ``reach``, then one step further on a side while some
    block's cost still falls at that edge by more than ``min_drop`` of it (at most ``max_shift``).

    A block's cost far from its own offset is flat or noisy (each normalised innovation capped), so
    each block is followed to its own minimum rather than a line fitted to the slopes of a narrow
    scan: at 22.7 s and −200 ppm the blocks' offsets reach 0.3 to 4.3 ms.

    Parameters
    ----------
    cost : callable
        ``cost(d0, k, centre=None)`` -> (B,) cost per time block for the IMU times ``t + d0 + k (t −
        t_ref)`` (d0 s, k s/s; ``centre``: the run whose preintegration a nearby shift may reuse),
        with ``t_block`` (B,) the blocks' centres − ``t_ref`` (s); an :class:`_InnovationCost`.
    x : ndarray (2,)
        The line (d0 s, k s/s) the shifts are about.
    step, max_shift : float
        Shift step and the widest shift (s).
    reach : int
        Steps each side scanned first.
    min_drop : float
        Relative fall of a block's cost at an edge that extends the scan there.

    Returns
    -------
    shifts : ndarray (S,)
        The shifts scanned (s, about ``x``, ascending).
    costs : ndarray (S, B)
        Their block costs.
    """
    centre = (x[0], x[1])
    cost(*centre)
    rows = {i: cost(x[0] + i * step, x[1], centre) for i in range(-reach, reach + 1)}
    lo, hi, limit = -reach, reach, max(reach, int(np.floor(max_shift / step + 1e-9)))
    while True:
        c = np.array([rows[i] for i in range(lo, hi + 1)])
        best = np.argmin(c, axis=0)
        up = hi < limit and bool(np.any((best == len(c) - 1) & (c[-2] - c[-1] > min_drop * c[-1])))
        down = lo > -limit and bool(np.any((best == 0) & (c[1] - c[0] > min_drop * c[0])))
        if not (up or down):
            return step * np.arange(lo, hi + 1), c
        for i in ([hi + 1] if up else []) + ([lo - 1] if down else []):
            rows[i] = cost(x[0] + i * step, x[1], centre)
        lo, hi = lo - down, hi + up


def coarse_line(cost, x, step, reach, min_blocks, max_shift, min_drop=0.03) -> np.ndarray:
    """The line through the blocks' minima of a coarse scan (:func:`coarse_scan`) about ``x``,
    weighted by their curvatures and refitted without the blocks whose minimum lies more than two
    steps off it (a flat block's noise).

    Parameters
    ----------
    cost, x, step, reach, max_shift, min_drop
        As for :func:`coarse_scan`.
    min_blocks : int
        Fewer blocks with a curvature: ``x`` is returned.

    Returns
    -------
    ndarray (2,)
        The line (offset at ``t_ref`` s, drift s/s): true time = t + x[0] + x[1] (t − t_ref).
    """
    shifts, costs = coarse_scan(cost, x, step, reach, max_shift, min_drop)
    v, a = _vertices(shifts, costs)
    d = x[0] + x[1] * cost.t_block + v
    keep = a > 0
    if keep.sum() < min_blocks:
        return x
    x_new = _line(cost.t_block, d, a, keep)
    near = keep & (np.abs(d - x_new[0] - x_new[1] * cost.t_block) <= 2 * step)
    return _line(cost.t_block, d, a, near) if near.sum() >= min_blocks else x_new


def _fine_rounds(cost, x, rnd, fine_step, far, min_blocks, max_rounds, settle, c_line=None) -> tuple:
    """Fine rounds from the round ``rnd`` (``_round``'s output) about the line ``x``: the next
    round about the line through its blocks until a round's offsets lie inside its shifts (at most
    ``max_rounds``); (d, a, costs, keep, cost at the final line (B,) or None)."""
    fine = fine_step * np.arange(-1, 2)
    d, a, costs, inside = rnd
    keep = a > 0
    for _ in range(max_rounds):
        x_new = _line(cost.t_block, d, a, keep)
        within = bool(inside[keep].all())
        if within and _moved(cost, x_new, x) < settle * fine_step:
            if c_line is None:                 # no run about a line yet: the parabolas' cost at it
                c_line = _cost_at(costs, fine_step, (x_new - x) @ np.vstack([np.ones(len(cost.t_block)),
                                                                             cost.t_block]))
            break                               # settled: this round is the answer
        x = x_new
        d, a, costs, inside = _round(cost, x, fine, far)
        c_line = costs[1]
        keep = a > 0
        if within or keep.sum() < min_blocks:  # a round about a line inside the shifts: final
            break
    return d, a, costs, keep, c_line


def innovation_timing(ekf, t, gyro, accel, obs, kind, rig, init, block_s=3.0, step=0.5e-3, reach=2,
                      fine_step=0.25e-3, min_blocks=3, max_rounds=3, settle=0.2, share=None,
                      first_order=True, max_shift=6e-3) -> dict:
    """Offset and drift correction of the IMU times from the filter's innovations.

    Parameters
    ----------
    ekf : ErrorStateKF
        The filter with its calibrated noise.
    t : ndarray (N,)
        IMU times (s, already corrected by the earlier estimates). gyro, accel (N, 3), sensor frame.
    obs, kind, rig, init
        As for :meth:`ErrorStateKF.run`.
    block_s : float
        Length of the time blocks (s; 4 to 40 blocks).
    step, reach : float, int
        The coarse scan (a block offset beyond ``2 fine_step`` of the first round's centre): uniform
        shifts ``step · (−reach … reach)`` (s), extended by ``step`` while a block's cost falls at an edge.
    fine_step : float
        The fine rounds' shifts: ``−fine_step, 0, +fine_step`` about the latest line (s).
    min_blocks : int
        Fewer blocks with a curvature: not identified.
    max_rounds : int
        Fine rounds after the first (or after the coarse scan's), at most.
    settle : float
        A round whose block offsets lie inside its shifts is the answer when its line lies within
        ``settle · fine_step`` of the round's centre at every block.
    share : SharedPreintegration, optional
        Given to the unshifted run (the IMU times ``t`` themselves): its preintegration is kept
        there for a later run of the caller over the same ``t`` (the final pass).
    first_order : bool
        A round's side runs (fine: ``±fine_step``, coarse: up to ``±reach · step``) reuse its centre
        run's preintegration, shifted to first order in time
        (:meth:`mocap.fusion.Propagation.time_shifted`), instead of preintegrating their own shifted
        IMU times (False: every run in full). The coarse scan's shifts beyond that run in full.
    max_shift : float
        The coarse scan's widest shift (s).

    Returns
    -------
    dict
        ``identified``, ``offset_s`` δ at ``t_ref_s`` and ``drift_ppm`` k·1e6 (true time = t + δ +
        k (t − t_ref)), their jackknife sigmas ``offset_sigma_s`` / ``drift_sigma_ppm``,
        ``cost_before`` / ``cost_after`` (summed capped normalised innovations; after: at the last
        round's centre, or, when the first round is the answer, its parabolas' cost at its line),
        ``blocks``, ``filter_runs``.
    """
    cost = _InnovationCost(ekf, t, gyro, accel, obs, kind, rig, init, block_s, share=share,
                           first_order=max(fine_step, reach * step) if first_order else 0.0)
    out = {"method": "innovations", "identified": False, "offset_s": 0.0, "drift_ppm": 0.0,
           "t_ref_s": float(cost.t_ref), "blocks": len(cost.t_block)}
    fine, far = fine_step * np.arange(-1, 2), 2 * fine_step
    x = np.zeros(2)
    d, a, costs, inside = _round(cost, x, fine, far)
    keep = a > 0
    if keep.sum() < min_blocks or not np.isfinite(cost.r).all():
        out["filter_runs"] = cost.runs
        return out
    c_zero, c_line = costs[1], None
    if np.any(np.abs(d - x[0] - x[1] * cost.t_block)[keep] >= far - 1e-12):    # beyond the extrapolation
        x = coarse_line(cost, x, step, reach, min_blocks, max_shift)
        d, a, costs, inside = _round(cost, x, fine, far)
        c_line = costs[1]
    d, a, costs, keep, c_line = _fine_rounds(cost, x, (d, a, costs, inside), fine_step, far, min_blocks,
                                             max_rounds, settle, c_line)
    c_line = c_zero if c_line is None else c_line
    out.update(cost_before=float(c_zero.sum()), cost_after=float(c_line.sum()), filter_runs=cost.runs)
    if keep.sum() < min_blocks:
        return out
    x = _line(cost.t_block, d, a, keep)
    sd = _line_sigmas(cost, d, a, keep)
    out.update(identified=True, offset_s=float(x[0]), drift_ppm=1e6 * float(x[1]), offset_sigma_s=float(sd[0]),
               drift_sigma_ppm=1e6 * float(sd[1]),
               block_offsets_s=d.tolist(), block_weights=a.tolist(), block_t_s=(cost.t_block + cost.t_ref).tolist())
    return out
