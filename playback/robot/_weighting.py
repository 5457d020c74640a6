"""Weighting matrices for the weighted least-norm IK: joint limits (Chan & Dubey 1995) and body collision.

W = diag(w) with w_i = 1 + a_i + b_i, where

* **joint limits** (Chan & Dubey 1995): H(q) = Σ (q_max − q_min)² / (4 (q_max − q)(q − q_min)),
  ∂H/∂q_i = (q_max − q_min)² (2q_i − q_max − q_min) / (4 (q_max − q_i)² (q_i − q_min)²);
  a_i = |∂H/∂q_i| while |∂H/∂q_i| is growing (the joint moves towards a limit), else 0 — so a joint
  moving away from its limit is not slowed down.  ∂H/∂q → ∞ at a limit, so a joint that reaches
  one stops moving.
* **body collision**: for each arm link and the robot's own body (torso, head), the closest points
  (compiled GJK on pybullet's own collision shapes, :mod:`playback.robot._distance`, or pybullet
  ``getClosestPoints``) give the distance d, the point on the arm and the unit normal n̂ (body →
  arm); between queries (at most ``tolerance`` of possible arm motion apart) the witness points
  are carried rigidly with their links, d ≈ n̂ · (p(q) − p_body).  P(q) = Σ_links p(d) with
  p(d) = max(0, 1/d − 1/d₀)² (d₀ = influence distance) down to a contact distance d_c (5 mm) and its
  tangent below d_c (so P stays finite and keeps falling as a link moves out of contact or
  penetration), with ∂d/∂q = n̂ᵀ J_p (J_p the positional Jacobian of the arm point), so
  ∂P/∂q = Σ −2 (1/d − 1/d₀) / d² · n̂ᵀ J_p (d ≥ d_c); b_i = gain · |∂P/∂q_i| while |∂P/∂q_i| is growing (the
  arm approaches the body), else 0.

All weights are dimensionless (joint angles in rad, distances in m).  Each term is capped at
``max_term`` (1e4): the joint is then effectively frozen, and the weights' spread stays within what
the network integrates well in float64.
"""
from __future__ import annotations

import copy

import numpy as np

from ._kernels import body_gradient, carried_contacts, growing_terms, limit_criterion, limit_gradient


def _growing(term, g, gain: float, out=None) -> np.ndarray:
    """min(gain |g_i|, term.max_term) where |g_i| ≥ ``term.previous_`` (all at the first call), else
    0, shape (n,), added to ``out`` if given; ``term.previous_`` becomes |g|."""
    first = term.previous_ is None
    if first:
        term.previous_ = np.empty(len(g))
    out = np.zeros(len(g)) if out is None else out
    growing_terms(g, term.previous_, first, gain, term.max_term, out)
    return out


class JointLimitWeighting:
    """Chan & Dubey (1995) joint-limit weights.

    Parameters
    ----------
    lower, upper : array_like, shape (n,)
        Joint limits (rad).

    Attributes
    ----------
    previous_ : ndarray, shape (n,) or None
        |∂H/∂q| at the previous call (the "moving towards the limit" test).
    """

    def __init__(self, lower, upper, max_term: float = 1e4):
        self.lower = np.asarray(lower, dtype=float)
        self.upper = np.asarray(upper, dtype=float)
        self.max_term = max_term
        self.previous_ = None

    def reset(self) -> "JointLimitWeighting":
        self.previous_ = None
        return self

    def criterion(self, q) -> float:
        """H(q) (dimensionless, ≥ n/…; +∞ at or beyond a limit)."""
        return limit_criterion(np.asarray(q, dtype=float), self.lower, self.upper)

    def gradient(self, q) -> np.ndarray:
        """∂H/∂q, shape (n,) (rad⁻¹); finite (distances to the limits floored at 1e-6 rad)."""
        out = np.empty(len(self.lower))
        limit_gradient(np.asarray(q, dtype=float), self.lower, self.upper, out)
        return out

    def terms(self, q, out=None) -> np.ndarray:
        """a_i of the module docstring, shape (n,): |∂H/∂q_i| if growing, else 0 (added to ``out``
        if given)."""
        return _growing(self, self.gradient(q), 1.0, out)


class BodyCollisionWeighting:
    """Body-collision weights from arm–torso/head distances (closest points of the collision shapes).

    Parameters
    ----------
    arm : playback.robot.Arm
        Supplies :meth:`~playback.robot.Arm.body_contacts` and point Jacobians.
    influence : float
        d₀ (m): pairs farther apart do not contribute.
    gain : float
        Scale of the collision term.
    max_term : float
        Cap of the term.
    lookahead : float
        Pairs are queried up to d₀ + lookahead (m), so far-away arms are not re-queried each step.
    lever : float
        Upper bound (m) of the distance of any arm point from any arm joint axis (shoulder to paddle
        rim ≈ 0.9 m), for the skip and re-query tests in :meth:`gradient`.
    tolerance : float
        Query the distances again once the arm may have moved this far (m, lever bound) since the last
        query; in between, each contact's witness point is carried rigidly with its link (first
        order). 0 queries at every call.
    contact : float
        d_c (m): below this distance P continues linearly (module docstring).
    distances : {"compiled", "pybullet"}
        Closest points from the compiled GJK on the arm's collision shapes
        (:meth:`~playback.robot.Arm.body_witnesses`; pybullet where a penetration has no unique answer) or
        from pybullet ``getClosestPoints`` (:meth:`~playback.robot.Arm.body_contacts`) at every query.

    Attributes
    ----------
    previous_ : ndarray or None
        |∂P/∂q| at the previous call.
    distance_ : float
        Minimum arm–body distance at the last call (m; d₀ + lookahead if none nearer): the queried
        value at a query, the carried witness estimate in between.
    criterion_ : float
        P(q) of the module docstring at the last call of :meth:`gradient` (dimensionless, from the
        same distances as the gradient; 0 when no pair is nearer than d₀).
    queries_, calls_ : int
        Distance queries and calls of :meth:`gradient` since the last :meth:`reset`.
    """

    def __init__(self, arm, influence: float = 0.15, gain: float = 0.05, max_term: float = 1e4,
                 lookahead: float = 0.06, lever: float = 1.0, tolerance: float = 0.05,
                 contact: float = 0.005, distances: str = "compiled"):
        if distances not in ("compiled", "pybullet"):
            raise ValueError(f"distances must be 'compiled' or 'pybullet', got {distances!r}")
        self.arm = arm
        self.influence = influence
        self.gain = gain
        self.max_term = max_term
        self.lookahead = lookahead
        self.lever = lever
        self.tolerance = tolerance
        self.contact = contact
        self.distances = distances
        self.reset()

    def reset(self) -> "BodyCollisionWeighting":
        self.previous_ = None
        self.distance_ = self.influence
        self.criterion_ = 0.0
        self._q_query = None
        self._d_query = 0.0
        self._witness = None
        self.queries_ = self.calls_ = 0
        return self

    def _query(self, q, transforms):
        """Exact contacts (arrays d (C,), moved-by counts k (C,), points (C, 3), normals (C, 3)), or
        None when no arm link is within reach; the witness points are kept in their link frames."""
        reach = self.influence + self.lookahead
        M = self.arm.link_transforms(q) if transforms is None else transforms
        self.queries_ += 1
        self._q_query = q.copy()
        C = -1
        if self.distances == "compiled":
            n = len(self.arm.arm_link_indices)
            out = (np.empty(n, dtype=np.int64), np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3)), np.empty(n),
                   np.empty((n, 3)))
            C = self.arm.body_witnesses(M, reach, out)
        if C >= 0:          # compiled: witness points of the query itself
            k, local, N, body, d, P = (a[:C] for a in out)
        else:               # pybullet
            contacts = self.arm.body_contacts(q, reach)
            C = len(contacts)
            d = np.array([c[0] for c in contacts])
            k = np.array([self.arm.moved_by(c[1]) for c in contacts], dtype=np.int64)
            P = np.array([c[2] for c in contacts]).reshape(C, 3)
            N = np.array([c[3] for c in contacts]).reshape(C, 3)
            local = np.einsum("nji,nj->ni", M[k - 1, :3, :3], P - M[k - 1, :3, 3])
            body = P - d[:, None] * N
        self._d_query = float(d.min()) if C else reach
        if not C:
            self._witness = None
            return None
        self._witness = (k, local, N, body, np.empty(C), np.empty((C, 3)))
        return d, k, P, N

    def _carried(self, q, transforms):
        """Contacts estimated from the witness points of the last query, carried with their links:
        point p = T_link(q) p_local, distance n̂ · (p − p_body) (exact to first order in the motion)."""
        if self._witness is None:
            return None
        k, local, N, body, d, P = self._witness
        M = self.arm.link_transforms(q) if transforms is None else transforms
        carried_contacts(M, k, local, N, body, d, P)     # into the witness's work arrays d, P
        return d, k, P, N

    def gradient(self, q, origins, axes, transforms=None) -> np.ndarray:
        """∂P/∂q, shape (7,), from the arm state ``q`` with joint frames ``origins``/``axes`` (7, 3).

        ``transforms`` (7, 4, 4): the link frames of ``q`` (:meth:`~playback.robot.Arm.link_transforms`)
        if the caller has them.

        No point of the arm is farther than ``lever`` (m) from any joint axis, so since the last
        query (at joints q₀, distance d) every body distance has changed by at most
        b = lever · Σ|q − q₀|. While b < d − d₀ the gradient is provably zero (no query);
        while b ≤ ``tolerance`` the contacts of the last query are carried with the links; beyond,
        the distances are queried again. ∂d/∂q_j = n̂ · (a_j × (p − o_j)) for the joints moving the link.
        """
        q = np.asarray(q, dtype=float)
        self.calls_ += 1
        self.criterion_ = 0.0
        moved = np.inf if self._q_query is None else self.lever * float(np.abs(q - self._q_query).sum())
        if moved < self._d_query - self.influence:
            return np.zeros(len(q))
        found = self._carried(q, transforms) if moved <= self.tolerance else self._query(q, transforms)
        if found is None:
            self.distance_ = self.influence + self.lookahead
            return np.zeros(len(q))
        d, k, P, N = found
        self.distance_ = float(d.min())
        # p(d) = (1/d − 1/d₀)² down to d_c, continued by its tangent below (contact, penetration)
        grad = np.empty(len(q))
        self.criterion_ = body_gradient(d, k, P, N, origins, axes, self.influence, self.contact, grad)
        return grad

    def terms(self, q, origins, axes, transforms=None, out=None) -> np.ndarray:
        """b_i of the module docstring, shape (7,) (added to ``out`` if given)."""
        return _growing(self, self.gradient(q, origins, axes, transforms), self.gain, out)


def _copied(value):
    """A copy of a weighting state value: arrays copied, tuples of them element by element, scalars
    and None as they are (what ``copy.deepcopy`` gives for these, without its generic dispatch)."""
    if isinstance(value, np.ndarray):
        return value.copy()
    if isinstance(value, tuple):
        return tuple(_copied(v) for v in value)
    if value is None or isinstance(value, (int, float, np.number)):
        return value
    return copy.deepcopy(value)


class Weighting:
    """The IK weighting matrix W = diag(1 + joint-limit term + body-collision term).

    Parameters
    ----------
    arm : playback.robot.Arm
    mode : {"full", "limits", "identity"}
        Both terms, the joint-limit term only, or W = I.
    influence, gain : float
        Passed to :class:`BodyCollisionWeighting`.
    """

    MODES = ("full", "limits", "identity")

    def __init__(self, arm, mode: str = "full", influence: float = 0.15, gain: float = 0.05):
        if mode not in self.MODES:
            raise ValueError(f"weighting must be one of {self.MODES}, got {mode!r}")
        self.arm = arm
        self.mode = mode
        self.limits = JointLimitWeighting(arm.lower, arm.upper)
        self.body = BodyCollisionWeighting(arm, influence=influence, gain=gain)

    def reset(self) -> "Weighting":
        self.limits.reset()
        self.body.reset()
        return self

    #: the terms' attributes carried from one call to the next (:meth:`memory`)
    MEMORY = {"limits": ("previous_",), "body": ("previous_", "distance_", "criterion_", "_q_query", "_d_query",
                                                 "_witness", "queries_", "calls_")}

    def memory(self) -> dict:
        """The terms' state carried between calls (copies; the arrays are updated in place by the
        compiled loop), for :meth:`recall`."""
        return {(part, name): _copied(getattr(getattr(self, part), name))
                for part, names in self.MEMORY.items() for name in names}

    def recall(self, memory: dict) -> None:
        """Continue from a state of :meth:`memory` (copied in)."""
        for (part, name), value in memory.items():
            setattr(getattr(self, part), name, _copied(value))

    def __call__(self, q, origins, axes, transforms=None) -> np.ndarray:
        """Diagonal of W, shape (7,), at joint angles ``q`` with joint frames ``origins``/``axes``
        (and optionally the link frames ``transforms`` (7, 4, 4) of ``q``)."""
        w = np.ones(len(q))
        if self.mode == "identity":
            return w
        self.limits.terms(q, out=w)
        if self.mode == "full":
            self.body.terms(q, origins, axes, transforms, out=w)
        return w
