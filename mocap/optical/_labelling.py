"""Marker labelling: which triangulated candidate is which paddle marker.

Per frame, every ordered tuple of distinct candidates that share no blob is scored by how well its
inter-point distances match the rig's inter-marker distances (robust to spurious extra points and
ghost matches). Where distances alone are ambiguous (a near-symmetric layout, three markers whose
sides differ by a few millimetres), continuity decides: consecutive frames are linked by matching
their centroid-relative marker configurations, and each linked run of frames takes the one
labelling that fits the geometry best summed over the whole run. An optional LED-cone term
penalises labellings that would have the paddle face turned away from a camera that saw it.
Everything is vectorised over frames.
"""
from __future__ import annotations

from dataclasses import dataclass
from itertools import combinations, permutations

import numpy as np

from ..base import InputError
from ..base import rotations as quat
from ._blocks import blocks
from ._pose import kabsch
from ._runs import choose_anchors

MAX_CANDIDATES = 10
"""Candidates per frame considered (lowest reprojection error first)."""
MAX_MARKERS = 6
"""Largest marker count labelled from unlabelled blobs (the tuple search grows as P!/(P-M)!)."""
MISSING_PENALTY = 25.0
"""χ² of a marker left unseen in a frame's labelling (paddles with 4 or more markers)."""


@dataclass
class Labels:
    """Labelling result.

    Attributes
    ----------
    markers : ndarray, shape (F, M, 3)
        Labelled marker positions, world frame (m); NaN where not labelled.
    candidate : ndarray of int, shape (F, M)
        Index into the candidate arrays of each labelled marker (-1 = none).
    cost : ndarray, shape (F,)
        Distance χ² of the chosen labelling (NaN where none).
    run : ndarray of int, shape (F,)
        Id of the continuity run each labelled frame belongs to (-1 = none).
    ambiguous : ndarray of bool, shape (F,)
        Frames with a geometrically valid labelling that is not decided (left unlabelled).
    """

    markers: np.ndarray
    candidate: np.ndarray
    cost: np.ndarray
    run: np.ndarray
    ambiguous: np.ndarray | None = None


def pad_by_frame(frame: np.ndarray, n_frames: int, order_key: np.ndarray | None = None,
                 max_per_frame: int = MAX_CANDIDATES) -> np.ndarray:
    """Index table ``(F, P)`` of the items of each frame (-1 = empty slot).

    Items of one frame are ordered by ``order_key`` (ascending) and at most ``max_per_frame`` kept.
    """
    frame = np.asarray(frame, dtype=int)
    key = np.zeros(len(frame)) if order_key is None else np.asarray(order_key, dtype=float)
    order = np.lexsort((key, frame))
    fs = frame[order]
    counts = np.bincount(fs, minlength=n_frames)
    start = np.concatenate([[0], np.cumsum(counts)[:-1]])
    rank = np.arange(len(fs)) - start[fs]
    P = int(min(max(counts.max(initial=0), 1), max_per_frame))
    table = np.full((n_frames, P), -1, dtype=int)
    keep = rank < P
    table[fs[keep], rank[keep]] = order[keep]
    return table


def _tuples(P: int, M: int) -> np.ndarray:
    """Candidate tuples ``(n_t, M)``: slot per marker out of ``P`` slots, slot ``P`` = unseen.

    All ordered M-tuples of distinct slots, then (for M ≥ 4) those with up to ``M − 3`` markers unseen.
    """
    parts = [np.array(list(permutations(range(P), M)), dtype=int).reshape(-1, M)]
    for k in range(1, M - 2):
        for gone in combinations(range(M), k):
            seen = [m for m in range(M) if m not in gone]
            sub = np.array(list(permutations(range(P), M - k)), dtype=int).reshape(-1, M - k)
            block = np.full((len(sub), M), P, dtype=int)
            block[:, seen] = sub
            parts.append(block)
    return np.concatenate(parts)


def _with_missing_slot(s: "_Slots") -> "_Slots":
    """The slots with one more, empty slot at index P (NaN position, no blobs, no conflicts)."""
    def pad(a, value, axis=1):
        shape = list(a.shape)
        shape[axis] = 1
        return np.concatenate([a, np.full(shape, value, dtype=a.dtype)], axis)

    D = pad(pad(s.D, np.nan, 2), np.nan, 1)
    conflict = pad(pad(s.conflict, False, 2), False, 1)
    return _Slots(pad(s.table, -1), pad(s.X, np.nan), pad(s.views, -1), D, conflict)


def _perm_tables(M: int):
    perms = np.array(list(permutations(range(M))), dtype=int)        # (Q, M)
    index = {tuple(p): i for i, p in enumerate(perms)}
    comp = np.array([[index[tuple(a[b])] for b in perms] for a in perms], dtype=int)   # a ∘ b
    inv = np.array([index[tuple(np.argsort(p))] for p in perms], dtype=int)
    return perms, comp, inv


def _prefix_compose(rel: np.ndarray, comp: np.ndarray) -> np.ndarray:
    """Inclusive scan ``S_f = rel_f ∘ rel_{f-1} ∘ … ∘ rel_0`` over permutation indices (log-step)."""
    S = rel.copy()
    k = 1
    while k < len(S):
        S[k:] = comp[S[k:], S[:-k]]
        k *= 2
    return S


@dataclass
class _Slots:
    """Per-frame candidate slots (F frames, P slots): candidate index ``table`` (F, P; -1 empty),
    positions ``X`` (F, P, 3), blob indices ``views`` (F, P, C), pair distances ``D`` (F, P, P) and
    ``conflict`` (F, P, P): the two share a blob."""

    table: np.ndarray
    X: np.ndarray
    views: np.ndarray
    D: np.ndarray
    conflict: np.ndarray


class MarkerLabeller:
    """Label candidate 3-D points as paddle markers.

    Parameters
    ----------
    model : ndarray, shape (M, 3)
        Marker positions, paddle frame (m).
    sigma : float
        Standard deviation of a triangulated inter-marker distance (m).
    gate : float
        Largest accepted error of any inter-marker distance (m).
    link_fraction : float
        Consecutive frames are linked when their centroid-relative configurations match with an
        RMS below ``link_fraction`` × the smallest marker spacing and the next-best relabelling is
        at least twice as far.
    cameras : list of Camera, optional
        With ``led_axis``, enables the LED-cone check.
    led_axis : ndarray, shape (M, 3), optional
        LED emission axes, paddle frame.
    led_half_angle : float
        LED cone half-angle (rad); a camera more than ``led_half_angle + cone_margin`` off an LED's
        axis cannot have seen it.
    cone_margin : float
        Tolerance (rad).
    cone_penalty : float
        χ² added per impossible (camera, marker) sighting.
    margin : float
        With frame times, a run's labels are kept only when its anchor beats every other by this χ².
    up_sigma, up_cap : float
        Standard deviation (rad) and cap (χ² per frame) of the measured-up term (``label(up_body=)``).
    up_world : array-like (3,)
        The world's up direction (unit, world frame).

    With ``M`` ≥ 4 markers any 3 of them (triangulated, fitting the distances) label a frame; each
    unseen marker costs :data:`MISSING_PENALTY`.
    """

    def __init__(self, model, sigma=0.0015, gate=0.012, link_fraction=0.3, cameras=None, led_axis=None,
                 led_half_angle=np.deg2rad(80.0), cone_margin=np.deg2rad(10.0), cone_penalty=50.0, margin=9.0,
                 up_sigma=np.deg2rad(5.0), up_cap=25.0, up_world=(0.0, 0.0, 1.0)):
        self.model = np.asarray(model, dtype=float)
        self.sigma = sigma
        self.gate = gate
        self.link_fraction = link_fraction
        self.cameras = cameras
        self.led_axis = None if led_axis is None else np.asarray(led_axis, dtype=float)
        self.led_half_angle = led_half_angle
        self.cone_margin = cone_margin
        self.cone_penalty = cone_penalty
        self.margin = margin
        self.up_sigma = up_sigma
        self.up_cap = up_cap
        self.up_world = np.asarray(up_world, dtype=float)

    def _slots(self, frame, X, views, n_frames, rms, model_distances, M) -> "_Slots":
        """Candidates padded into per-frame slots, pruned to those with at least 2 partners (any 3 markers
        give a pose) at some inter-marker distance that share no blob with them."""
        F = n_frames
        X = np.asarray(X, dtype=float)
        views = np.asarray(views, dtype=int)
        if len(X):
            views = views.reshape(len(X), -1)
        else:
            views = views.reshape(0, max(views.shape[-1] if views.ndim > 1 else 1, 1))
        table = pad_by_frame(frame, F, rms)                              # (F,P)
        P = table.shape[1]
        valid = table >= 0
        idx = np.where(valid, table, 0)
        Xp = np.where(valid[..., None], X[idx] if len(X) else np.zeros((F, P, 3)), np.nan)
        Vp = np.where(valid[..., None], views[idx] if len(X) else -np.ones((F, P, views.shape[1]), int), -1)
        D = _pair_distances(Xp)                                          # (F,P,P)
        conflict = np.zeros(D.shape, dtype=bool)                         # (F,P,P) share a blob
        for c in range(Vp.shape[-1]):
            v = Vp[..., c]
            conflict |= (v[:, :, None] == v[:, None]) & (v[:, :, None] >= 0)
        compat = np.zeros(D.shape, dtype=bool)
        for dm in model_distances:
            compat |= np.abs(D - dm) <= self.gate
        compat &= ~conflict
        keep = valid & (compat.sum(-1) >= 2)                             # part of some 3 markers
        if not keep.all():
            order = np.argsort(~keep, axis=1, kind="stable")
            P = max(int(keep.sum(1).max(initial=0)), 1)
            order = order[:, :P]
            sel = np.take_along_axis(keep, order, 1)
            table = np.where(sel, np.take_along_axis(table, order, 1), -1)
            valid = table >= 0
            Xp = np.where(valid[..., None], np.take_along_axis(Xp, order[..., None], 1), np.nan)
            Vp = np.where(valid[..., None], np.take_along_axis(Vp, order[..., None], 1), -1)
            D = np.take_along_axis(np.take_along_axis(D, order[:, :, None], 1), order[:, None, :], 2)
            D = np.where(valid[:, :, None] & valid[:, None], D, np.nan)
            conflict = np.take_along_axis(np.take_along_axis(conflict, order[:, :, None], 1), order[:, None, :], 2)
        return _Slots(table, Xp, Vp, D, conflict)

    def label(self, frame: np.ndarray, X: np.ndarray, views: np.ndarray, n_frames: int,
              rms: np.ndarray | None = None, t: np.ndarray | None = None,
              up_body: np.ndarray | None = None) -> Labels:
        """Label candidates.

        Parameters
        ----------
        frame : ndarray of int, shape (K,)
            Frame index of each candidate.
        X : ndarray, shape (K, 3)
            Candidate positions, world frame (m).
        views : ndarray of int, shape (K, C)
            Blob index per camera (-1 = unseen); candidates sharing a blob exclude each other.
        n_frames : int
        rms : ndarray, shape (K,), optional
            Reprojection error, to keep the best candidates in crowded frames.
        t : ndarray, shape (F,), optional
            Frame times (s). With them, runs are linked through the predicted orientation and
            anchors chosen jointly (:func:`~mocap.optical._runs.choose_anchors`); frames of runs
            still undecided by ``margin`` are left unlabelled (``Labels.ambiguous``). Without them,
            each run takes its best anchor.
        up_body : ndarray, shape (F, 3), optional
            Measured "up" direction (unit, paddle frame; NaN where unknown), e.g. the
            accelerometer at rest: a labelling whose orientation tilts it away from the world's
            up costs ``(angle / up_sigma)²``, capped at ``up_cap``.

        Returns
        -------
        Labels
        """
        model = self.model
        M = len(model)
        if M > MAX_MARKERS:
            raise InputError(f"labelling unlabelled blobs supports at most {MAX_MARKERS} markers, the paddle has {M}",
                             field="paddle.markers")
        F = n_frames
        Dm = np.linalg.norm(model[:, None] - model[None], axis=-1)      # model inter-marker distances
        iu, ju = np.triu_indices(M, 1)
        slots = self._slots(frame, X, views, F, rms, Dm[iu, ju], M)
        P = slots.table.shape[1]
        empty = np.zeros(F, dtype=bool)
        out = Labels(np.full((F, M, 3), np.nan), np.full((F, M), -1, int), np.full(F, np.nan), np.full(F, -1, int),
                     empty)
        T = _tuples(P, M)
        if len(T) == 0 or F == 0:
            return out
        slots = _with_missing_slot(slots)                                # slot P = "marker not seen"
        table, Xp, Vp = slots.table, slots.X, slots.views
        best, has = self._best_tuples(slots, T, Dm, iu, ju, P)
        tau = T[best]                                                    # (F,M) slots
        perms, comp, inv = _perm_tables(M)
        Q = len(perms)
        cost, up_cost = self._relabelling_costs(Xp, Vp, tau, perms, Dm, iu, ju, P, up_body)
        cost = np.where(has[:, None], cost, np.inf)
        link, rel = self._links(Xp, tau, perms, has, Dm[iu, ju].min(), P)
        Pcum = _prefix_compose(rel, comp)
        start = np.ones(F, dtype=bool)
        start[1:] = ~link
        run = np.cumsum(start) - 1
        first = np.flatnonzero(start)
        G = comp[Pcum, inv[Pcum[first][run]]]                           # within-run composition
        # Anchor per run: labelling o_f = G_f ∘ a minimising the run's summed cost.
        choice = comp[G[:, None], np.arange(Q)[None]]                    # (F,Q) perm index per anchor
        fc = np.take_along_axis(cost, choice, 1)
        fc = np.where(np.isfinite(fc), fc, 1e6)
        total = np.add.reduceat(fc, first, axis=0)                       # (runs,Q)
        if up_cost is not None:
            total = total + np.add.reduceat(np.take_along_axis(up_cost, choice, 1), first, axis=0)
        if t is None:
            anchor, decided = np.argmin(total, 1), np.ones(len(first), dtype=bool)
        else:
            def orientation(frames, anchors):
                sl = np.take_along_axis(tau[frames][:, None], perms[choice[frames[:, None], anchors]], 2)
                return quat.from_matrix(self._rotation(Xp[frames[:, None, None], sl]))
            anchor, decided = choose_anchors(np.asarray(t, dtype=float), total, first, has[first], orientation,
                                             self.margin)
        chosen = choice[np.arange(F), anchor[run]]
        final = cost[np.arange(F), chosen]
        ok = has & np.isfinite(final) & decided[run]
        out.ambiguous = has & np.isfinite(final) & ~decided[run]
        lab_slots = np.take_along_axis(tau, perms[chosen], 1)            # (F,M)
        cand = np.take_along_axis(table, lab_slots, 1)
        out.candidate[ok] = cand[ok]
        out.markers[ok] = Xp[np.arange(F)[:, None], lab_slots][ok]
        out.cost[ok] = final[ok]
        out.run[ok] = run[ok]
        return out

    def _relabelling_costs(self, Xp, Vp, tau, perms, Dm, iu, ju, P, up_body) -> tuple:
        """Costs ``(F, Q)`` of the ``Q = M!`` relabellings ``perms`` of each frame's chosen slots ``tau``
        (F, M): distances, missing markers and the LED-cone term; and, with ``up_body``, their
        up-direction cost ``(F, Q)`` (:meth:`_up_cost`; else None). A block of frames at a time: the
        ``(F, Q, M, …)`` temporaries of an hour at once were ~300 MB (each frame's costs are the same)."""
        F, Q = len(tau), len(perms)
        up = None if up_body is None else np.asarray(up_body, dtype=float)
        cost, up_cost = np.empty((F, Q)), (None if up is None else np.empty((F, Q)))
        for b in blocks(F):
            tb, Xb = tau[b], Xp[b]
            lab = tb[:, perms]                                           # (f,Q,M)
            Xs = np.take_along_axis(Xb[:, None], lab[..., None], axis=2)  # (f,Q,M,3)
            dX = [Xs[:, :, iu, i] - Xs[:, :, ju, i] for i in range(3)]  # (f,Q,npairs) per coordinate
            Dq = np.sqrt(dX[0] * dX[0] + dX[1] * dX[1] + dX[2] * dX[2])
            sq = (Dq - Dm[iu, ju]) ** 2
            c = np.sum(np.where(np.isfinite(sq), sq, 0.0), -1) / self.sigma ** 2 + \
                MISSING_PENALTY * (tb == P).sum(1)[:, None]              # (f,Q)
            if self.cameras is not None and self.led_axis is not None:
                c = c + self._cone_cost(Xs, np.take_along_axis(Vp[b][:, None], lab[..., None], axis=2),
                                        Xb[np.arange(len(tb))[:, None], tb], perms)
            cost[b] = c
            if up_cost is not None:
                up_cost[b] = self._up_cost(Xs, up[b])
        return cost, up_cost

    def _best_tuples(self, slots, T, Dm, iu, ju, P) -> tuple:
        """Best-fitting tuple ``(F,)`` (index into ``T``) of every frame and whether it fits at all ``(F,)``."""
        D, conflict = slots.D, slots.conflict
        F = len(D)
        miss = (T[:, iu] == P) | (T[:, ju] == P)                         # (n_t,npairs) pair with an unseen marker
        penalty = MISSING_PENALTY * (T == P).sum(1)
        best = np.zeros(F, dtype=int)
        has = np.zeros(F, dtype=bool)
        step = max(1, int(4e6 // (len(T) * len(iu))))                   # bounded memory
        for a in range(0, F, step):
            b = min(F, a + step)
            err = D[a:b, T[:, iu], T[:, ju]] - Dm[iu, ju]                # (f,n_t,npairs)
            if miss.any():
                err = np.where(miss, 0.0, err)
            bad = conflict[a:b, T[:, iu], T[:, ju]].any(-1) | ~np.isfinite(err).all(-1) | \
                (np.abs(err) > self.gate).any(-1)
            chi2 = np.where(bad, np.inf, np.sum(err ** 2, -1) / self.sigma ** 2 + penalty)
            best[a:b] = np.argmin(chi2, axis=1)
            has[a:b] = np.isfinite(chi2[np.arange(b - a), best[a:b]])
        return best, has

    def _links(self, Xp, tau, perms, has, spacing, P) -> tuple:
        """Continuity links between consecutive frames: ``link`` (F-1,) and the relabelling ``rel`` (F,)
        (perm index; 0 = identity) that carries frame f-1's labels to frame f.

        Configurations are compared centroid-relative, over the markers seen in both frames."""
        F = len(tau)
        Q = len(perms)
        Y = Xp[np.arange(F)[:, None], tau]                                # (F,M,3) slot order
        missing = bool((tau == P).any())
        e = np.empty((max(F - 1, 0), Q))
        for b in blocks(F - 1):                                          # memory: a block of frames at a time
            e[b] = self._link_errors(Y[b.start:b.stop + 1], perms, missing)
        order = np.argsort(e, axis=1)
        e1 = np.take_along_axis(e, order[:, :1], 1)[:, 0]
        e2 = np.take_along_axis(e, order[:, 1:2], 1)[:, 0] if Q > 1 else np.full(F - 1, np.inf)
        link = has[1:] & has[:-1] & (e1 < self.link_fraction * spacing) & (e2 > 2.0 * e1)
        rel = np.zeros(F, dtype=int)                                     # identity is perms[0]
        rel[1:] = np.where(link, order[:, 0], 0)
        return link, rel

    @staticmethod
    def _link_errors(Y, perms, missing) -> np.ndarray:
        """Centroid-relative RMS distance ``(F-1, Q)`` from frame f-1's points to frame f's under each
        relabelling, over the markers seen in both (``missing``: some may be unseen). Y (F,M,3)."""
        if not missing:
            Y = Y - Y.mean(1, keepdims=True)
            Yq = Y[:, perms]                                             # (F,Q,M,3): slot perms[q][m]
            return np.sqrt(np.mean(np.sum((Yq[1:] - Y[:-1, None]) ** 2, -1), -1))   # (F-1,Q)
        Yq = Y[:, perms][1:]
        Y0 = np.broadcast_to(Y[:-1, None], Yq.shape)
        common = (np.isfinite(Yq).all(-1) & np.isfinite(Y0).all(-1))[..., None]   # (F-1,Q,M,1)
        n = common.sum(2)
        c1 = np.where(common, Yq, 0).sum(2, keepdims=True) / np.maximum(n, 1)[:, :, None]
        c0 = np.where(common, Y0, 0).sum(2, keepdims=True) / np.maximum(n, 1)[:, :, None]
        d2 = np.where(common, (Yq - c1) - (Y0 - c0), 0.0)
        e = np.sqrt(np.sum(d2 ** 2, (-1, -2)) / np.maximum(n[..., 0], 1))
        return np.where(n[..., 0] >= 3, e, np.inf)

    def _rotation(self, points: np.ndarray) -> np.ndarray:
        """Rotations ``(..., 3, 3)`` (paddle → world) of labelled points ``(..., M, 3)`` (NaN = unseen)."""
        if len(self.model) == 3:
            return triad_rotation(self.model, points)
        return kabsch(self.model, points)[0]

    def _up_cost(self, Xs: np.ndarray, up_body: np.ndarray) -> np.ndarray:
        """χ² ``(F, Q)`` of the measured up direction ``up_body`` (F, 3) against each relabelling ``Xs`` (F,Q,M,3)."""
        R = self._rotation(Xs)                                           # (F,Q,3,3)
        up = np.asarray(up_body, dtype=float)
        u = np.einsum("fqij,fj->fqi", R, np.where(np.isfinite(up), up, 0.0))
        cos = np.clip(u @ self.up_world, -1.0, 1.0)
        c = (np.arccos(cos) / self.up_sigma) ** 2
        # where the up fits no labelling (a mount rotation typed wrong) the least misfit one is preferred,
        # by at most the cap: the fusion can then find the mount from the poses of one consistent frame
        best = np.where(np.isfinite(c), c, np.inf).min(axis=1, initial=np.inf, keepdims=True)
        best = np.where(np.isfinite(best) & (best > self.up_cap), best, 0.0)
        c = np.minimum(c - best, self.up_cap)
        return np.where(np.isfinite(up).all(-1)[:, None] & np.isfinite(c), c, 0.0)

    def _cone_cost(self, Xs: np.ndarray, Vs: np.ndarray, Y: np.ndarray | None = None,
                   perms: np.ndarray | None = None) -> np.ndarray:
        """χ² penalty of sightings outside the LED cones. Xs (F,Q,M,3), Vs (F,Q,M,C) → (F,Q).

        When ``Xs[:, q] = Y[:, perms[q]]`` (the relabellings of one point set ``Y`` (F,M,3)), the
        directions to the cameras are computed once per point and gathered. Runs a block of frames
        at a time (memory).
        """
        parts = blocks(len(Xs))
        if len(parts) > 1:
            return np.concatenate([self._cone_cost(Xs[b], Vs[b], None if Y is None else Y[b], perms) for b in parts])
        R = triad_rotation(self.model, Xs) if len(self.model) == 3 else kabsch(self.model, Xs)[0]   # (F,Q,3,3)
        axis = np.swapaxes(R @ self.led_axis.T, -1, -2)                 # (F,Q,M,3) world
        centers = np.stack([c.center for c in self.cameras])             # (C,3)
        if Y is None:
            to_cam = centers[None, None, None] - Xs[..., None, :]        # (F,Q,M,C,3)
            to_cam /= np.linalg.norm(to_cam, axis=-1, keepdims=True)
            t0, t1, t2 = to_cam[..., 0], to_cam[..., 1], to_cam[..., 2]
        else:
            u = centers[None, None] - Y[..., None, :]                    # (F,M,C,3)
            u /= np.linalg.norm(u, axis=-1, keepdims=True)
            # gathered per coordinate: (F,Q,M,C) each
            t0, t1, t2 = (np.ascontiguousarray(u[..., i])[:, perms] for i in range(3))
        cosang = axis[..., 0, None] * t0 + axis[..., 1, None] * t1 + axis[..., 2, None] * t2   # (F,Q,M,C)
        limit = np.cos(min(np.pi, self.led_half_angle + self.cone_margin))
        violate = (cosang < limit) & (Vs >= 0)
        return self.cone_penalty * np.nan_to_num(violate.sum((-1, -2)).astype(float))


def _pair_distances(X: np.ndarray) -> np.ndarray:
    """Distances ``(..., P, P)`` between the points ``(..., P, 3)`` (NaN propagates)."""
    x0, x1, x2 = (np.ascontiguousarray(X[..., i]) for i in range(3))
    d0 = x0[..., :, None] - x0[..., None, :]
    d1 = x1[..., :, None] - x1[..., None, :]
    d2 = x2[..., :, None] - x2[..., None, :]
    return np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)


def _triad(P):
    """Orthonormal frame ``(..., 3, 3)`` (columns e1, e2, e3) of three points ``(..., 3, 3)``.

    Written on coordinate arrays (no small trailing axes: numpy's inner loops stay long).
    """
    p0, p1, p2 = P[..., 0, :], P[..., 1, :], P[..., 2, :]
    ax, ay, az = p1[..., 0] - p0[..., 0], p1[..., 1] - p0[..., 1], p1[..., 2] - p0[..., 2]
    n = np.sqrt(ax * ax + ay * ay + az * az)
    ax, ay, az = ax / n, ay / n, az / n                                  # e1
    bx, by, bz = p2[..., 0] - p0[..., 0], p2[..., 1] - p0[..., 1], p2[..., 2] - p0[..., 2]
    cx, cy, cz = ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx
    n = np.sqrt(cx * cx + cy * cy + cz * cz)
    cx, cy, cz = cx / n, cy / n, cz / n                                  # e3
    dx, dy, dz = cy * az - cz * ay, cz * ax - cx * az, cx * ay - cy * ax  # e2 = e3 × e1
    out = np.empty(P.shape)
    out[..., 0, 0], out[..., 1, 0], out[..., 2, 0] = ax, ay, az
    out[..., 0, 1], out[..., 1, 1], out[..., 2, 1] = dx, dy, dz
    out[..., 0, 2], out[..., 1, 2], out[..., 2, 2] = cx, cy, cz
    return out


def triad_rotation(model: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Rotation (body → world) from three points by the TRIAD construction (no SVD, fast).

    Exact for noise-free points; with noise a close approximation of Kabsch, enough for
    plausibility tests. ``model`` (3, 3) body frame, ``points`` (..., 3, 3) world → (..., 3, 3).
    """
    return _triad(points) @ _triad(np.asarray(model, dtype=float)).T


def label_by_prediction(frame: np.ndarray, X: np.ndarray, predicted: np.ndarray, gate: float,
                        taken: np.ndarray | None = None) -> np.ndarray:
    """Label points by the nearest predicted marker (for partial frames).

    Parameters
    ----------
    frame : ndarray of int, shape (K,)
    X : ndarray, shape (K, 3) or (K, 2)
        Points (world m, or pixels for a single camera).
    predicted : ndarray, shape (F, M, 3) or (F, M, 2)
        Predicted marker positions (NaN = no prediction).
    gate : float
        Largest accepted distance to the predicted marker; the next predicted marker must be at
        least twice as far.
    taken : ndarray of bool, shape (F, M), optional
        Markers already labelled (not assigned again).

    Returns
    -------
    ndarray of int, shape (K,)
        Marker index per point (-1 = unlabelled). Where two points claim one marker, the nearer wins.
    """
    frame = np.asarray(frame, dtype=int)
    if len(frame) == 0:
        return np.zeros(0, dtype=int)
    d = np.linalg.norm(predicted[frame] - X[:, None], axis=-1)          # (K,M)
    if taken is not None:
        d = np.where(taken[frame], np.inf, d)
    d = np.where(np.isfinite(d), d, np.inf)
    order = np.argsort(d, axis=1)
    d1 = np.take_along_axis(d, order[:, :1], 1)[:, 0]
    d2 = np.take_along_axis(d, order[:, 1:2], 1)[:, 0] if d.shape[1] > 1 else np.full(len(d), np.inf)
    lab = np.where((d1 < gate) & (d2 > 2 * d1), order[:, 0], -1)
    # resolve duplicates: keep the nearest point per (frame, marker)
    sel = np.flatnonzero(lab >= 0)
    if len(sel):
        key = frame[sel] * d.shape[1] + lab[sel]
        o = np.lexsort((d1[sel], key))
        dup = np.zeros(len(o), dtype=bool)
        dup[1:] = key[o][1:] == key[o][:-1]
        lab[sel[o[dup]]] = -1
    return lab
