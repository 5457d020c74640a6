"""Arm–body distances from the robot's own collision geometry, compiled (numba, ``cache=True``).

The shapes are those pybullet builds from the URDF, so the distances are pybullet's
``getClosestPoints`` (checked side by side in the tests) without a pybullet call per link pair:

* a **box** is its core box (half-extents less the margin) swept by a sphere of the margin
  (``btBoxShape``: the margin rounds the edges inside the stated size);
* a **sphere** is its centre swept by its radius; a **capsule** (pybullet's URDF extension; length =
  distance between the cap centres) its axis segment swept by its radius;
* a **cylinder** is the convex hull of 32 points on each cap (``x = r sin(2πi/32)``,
  ``y = r cos(2πi/32)``, ``z = ±L/2``, pybullet's URDF import without the implicit-cylinder flag)
  swept by the margin.

Every core is a polytope given by its vertices, so GJK on the cores (Gilbert–Johnson–Keerthi, the
closest point of each simplex by its sub-simplices) ends at the exact closest features; the
distance is the cores' distance less both radii (negative = penetration of the swept parts).
Cores that touch or overlap (deep penetration) are not handled: the query reports failure and the
caller asks pybullet.  Frames: table frame, m.
"""
from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass

import numpy as np
from numba import njit

from mocap.base import rotations as quat

MARGIN = 0.001
"""pybullet's default URDF collision margin (m) of boxes and convex hulls."""
CYLINDER_POINTS = 32
"""Points per cap of pybullet's convex hull of a URDF cylinder."""


def _core(geometry: ET.Element) -> tuple[np.ndarray, float]:
    """Core vertices (V, 3) in the collision frame and the sweep radius (m) of a URDF ``<geometry>``."""
    g = geometry[0]
    if g.tag == "box":
        h = np.array([float(x) for x in g.get("size").split()]) / 2.0 - MARGIN
        corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float)
        return corners * h, MARGIN
    if g.tag == "sphere":
        return np.zeros((1, 3)), float(g.get("radius"))
    if g.tag == "capsule":
        half = float(g.get("length")) / 2.0
        return np.array([[0.0, 0.0, -half], [0.0, 0.0, half]]), float(g.get("radius"))
    if g.tag == "cylinder":
        r, half = float(g.get("radius")), float(g.get("length")) / 2.0
        a = 2.0 * np.pi * np.arange(CYLINDER_POINTS) / CYLINDER_POINTS
        ring = np.stack([r * np.sin(a), r * np.cos(a)], axis=1)
        return np.vstack([np.column_stack([ring, np.full(len(a), z)]) for z in (half, -half)]), MARGIN
    raise ValueError(f"collision geometry {g.tag!r} is not supported")


def _origin(el: ET.Element | None) -> np.ndarray:
    """Homogeneous transform (4, 4) of a URDF ``<origin>`` (identity if absent)."""
    T = np.eye(4)
    if el is not None:
        T[:3, 3] = [float(x) for x in el.get("xyz", "0 0 0").split()]
        T[:3, :3] = quat.rpy_matrix([float(x) for x in el.get("rpy", "0 0 0").split()])
    return T


@dataclass
class CollisionShapes:
    """Convex collision shapes of some links, each rigidly attached to a frame.

    Attributes
    ----------
    link : ndarray, shape (S,)
        pybullet link index of each shape.
    frame : ndarray, shape (S,)
        Index of the frame the shape is fixed to (arm: ``moved_by − 1``, the link frames of
        :meth:`~playback.robot.Arm.link_transforms`; body: −1, the table frame).
    start : ndarray, shape (S + 1,)
        Shape s has the vertices ``vertices[start[s]:start[s+1]]``.
    vertices : ndarray, shape (V, 3)
        Core vertices in the shape's frame (m).
    radius : ndarray, shape (S,)
        Sweep radius (m).
    center : ndarray, shape (S, 3)
        Centroid of the core vertices, in the shape's frame (m).
    bound : ndarray, shape (S,)
        Largest distance of a core vertex from ``center`` (m; for culling).
    """

    link: np.ndarray
    frame: np.ndarray
    start: np.ndarray
    vertices: np.ndarray
    radius: np.ndarray
    center: np.ndarray
    bound: np.ndarray

    @classmethod
    def from_urdf(cls, path, links) -> "CollisionShapes":
        """The ``<collision>`` shapes of ``links`` {pybullet link index: (URDF link name, frame index,
        link frame (4, 4) in that frame)}, in the order given."""
        root = ET.parse(path).getroot()
        by_name = {el.get("name"): el for el in root.findall("link")}
        link, frame, verts, radius, center, bound = [], [], [], [], [], []
        for index, (name, f, T_link) in links.items():
            for col in by_name[name].findall("collision"):
                V, r = _core(col.find("geometry"))
                T = T_link @ _origin(col.find("origin"))
                V = V @ T[:3, :3].T + T[:3, 3]
                link.append(index)
                frame.append(f)
                verts.append(V)
                radius.append(r)
                center.append(V.mean(axis=0))
                bound.append(float(np.linalg.norm(V - center[-1], axis=1).max()))
        start = np.concatenate([[0], np.cumsum([len(v) for v in verts])]).astype(np.int64)
        return cls(np.array(link, dtype=np.int64), np.array(frame, dtype=np.int64), start, np.vstack(verts),
                   np.array(radius), np.array(center), np.array(bound))


# ----------------------------------------------------------------------------- GJK
# sub-simplices of a 4-point simplex (bit masks) by size, so a smaller one wins a tie
_MASKS = np.array([1, 2, 4, 8, 3, 5, 6, 9, 10, 12, 7, 11, 13, 14, 15], dtype=np.int64)


@njit(cache=True)
def _support(V, a, b, dx, dy, dz):
    """Index in V[a:b] of the vertex farthest along (dx, dy, dz) (first of equals)."""
    best, arg = -np.inf, a
    for i in range(a, b):
        s = V[i, 0] * dx + V[i, 1] * dy + V[i, 2] * dz
        if s > best:
            best, arg = s, i
    return arg


@njit(cache=True)
def _closest_on_simplex(W, count, lam, G, rhs, mu, idx):
    """Closest point to the origin of the simplex W[:count] (count ≤ 4): the best sub-simplex
    whose affine closest point has no negative barycentric coordinate. Writes the coordinates
    (0 outside the chosen sub-simplex) into ``lam`` (4,); returns the squared distance.
    Scratch: G (3, 3), rhs, mu (3,), idx (4,) int."""
    best = np.inf
    for m in _MASKS:
        if m >> count:
            continue
        s = 0
        for j in range(count):
            if m >> j & 1:
                idx[s] = j
                s += 1
        y0 = idx[0]
        k = s - 1
        for r in range(k):
            for c in range(k):
                acc = 0.0
                for e in range(3):
                    acc += (W[idx[r + 1], e] - W[y0, e]) * (W[idx[c + 1], e] - W[y0, e])
                G[r, c] = acc
            acc = 0.0
            for e in range(3):
                acc -= (W[idx[r + 1], e] - W[y0, e]) * W[y0, e]
            rhs[r] = acc
        ok = True
        if k > 0:   # Gaussian elimination with partial pivoting, k ≤ 3
            for c in range(k):
                p = c
                for r in range(c + 1, k):
                    if abs(G[r, c]) > abs(G[p, c]):
                        p = r
                if abs(G[p, c]) < 1e-30:
                    ok = False
                    break
                if p != c:
                    for e in range(k):
                        G[c, e], G[p, e] = G[p, e], G[c, e]
                    rhs[c], rhs[p] = rhs[p], rhs[c]
                for r in range(c + 1, k):
                    f = G[r, c] / G[c, c]
                    for e in range(c, k):
                        G[r, e] -= f * G[c, e]
                    rhs[r] -= f * rhs[c]
            if ok:
                for r in range(k - 1, -1, -1):
                    acc = rhs[r]
                    for e in range(r + 1, k):
                        acc -= G[r, e] * mu[e]
                    mu[r] = acc / G[r, r]
        if not ok:
            continue
        l0 = 1.0
        neg = False
        for r in range(k):
            l0 -= mu[r]
            if mu[r] < 0.0:
                neg = True
        if neg or l0 < 0.0:
            continue
        px = l0 * W[y0, 0]
        py = l0 * W[y0, 1]
        pz = l0 * W[y0, 2]
        for r in range(k):
            px += mu[r] * W[idx[r + 1], 0]
            py += mu[r] * W[idx[r + 1], 1]
            pz += mu[r] * W[idx[r + 1], 2]
        dd = px * px + py * py + pz * pz
        if dd < best:
            best = dd
            lam[:] = 0.0
            lam[y0] = l0
            for r in range(k):
                lam[idx[r + 1]] = mu[r]
    return best


@njit(cache=True)
def core_distance(VA, a0, a1, VB, b0, b1, v0, pa, pb, scratch, iscratch):
    """Closest points of the convex hulls of VA[a0:a1] and VB[b0:b1] (GJK from the direction
    ``v0`` (3,), e.g. centroid A − centroid B), into ``pa``, ``pb`` (3,); returns their distance (m),
    or −1.0 when the hulls touch or overlap.  Scratch: :func:`gjk_scratch`."""
    W, A, B, G = scratch[0:4, :3], scratch[4:8, :3], scratch[8:12, :3], scratch[12:15, :3]
    lam, rhs, mu = scratch[15], scratch[16, :3], scratch[17, :3]
    ia, ib, idx = iscratch[0], iscratch[1], iscratch[2]
    lam[:] = 0.0
    vx, vy, vz = v0[0], v0[1], v0[2]
    count = 0
    vv = vx * vx + vy * vy + vz * vz
    for _ in range(64):
        i = _support(VA, a0, a1, -vx, -vy, -vz)
        j = _support(VB, b0, b1, vx, vy, vz)
        wx, wy, wz = VA[i, 0] - VB[j, 0], VA[i, 1] - VB[j, 1], VA[i, 2] - VB[j, 2]
        if count > 0 and vv - (vx * wx + vy * wy + vz * wz) <= 1e-13 * vv:
            break                                      # no support point nearer: v is the closest
        repeat = False
        for s in range(count):
            if ia[s] == i and ib[s] == j:
                repeat = True
        if repeat:
            break
        W[count, 0], W[count, 1], W[count, 2] = wx, wy, wz
        A[count] = VA[i]
        B[count] = VB[j]
        ia[count], ib[count] = i, j
        count += 1
        dd = _closest_on_simplex(W, count, lam, G, rhs, mu, idx)
        # keep the supporting sub-simplex only
        s = 0
        for r in range(count):
            if lam[r] > 0.0:
                W[s] = W[r]
                A[s] = A[r]
                B[s] = B[r]
                ia[s], ib[s] = ia[r], ib[r]
                lam[s] = lam[r]
                s += 1
        count = s
        vx = vy = vz = 0.0
        for r in range(count):
            vx += lam[r] * W[r, 0]
            vy += lam[r] * W[r, 1]
            vz += lam[r] * W[r, 2]
        vv = dd
        if vv < 1e-24 or count == 4:
            return -1.0
    pa[:] = 0.0
    pb[:] = 0.0
    for r in range(count):
        for e in range(3):
            pa[e] += lam[r] * A[r, e]
            pb[e] += lam[r] * B[r, e]
    return math.sqrt(vv)


def gjk_scratch() -> tuple[np.ndarray, np.ndarray]:
    """Scratch arrays of :func:`core_distance`: floats (18, 4) and ints (3, 4)."""
    return np.zeros((18, 4)), np.zeros((3, 4), dtype=np.int64)


@njit(cache=True)
def body_witnesses(M, arm_link, arm_frame, arm_start, arm_vertices, arm_radius, arm_center, arm_bound, links,
                   body_start, body_vertices, body_radius, body_center, body_bound, reach, wk, wlocal, wN, wbody,
                   wd, wP, world, scratch, iscratch):
    """The nearest body point of each arm link (``links`` (L,), pybullet indices) within ``reach``
    (m), as :meth:`~playback.robot.Arm.body_contacts` gives them, and their witness points.

    Arm shapes (``arm_*``, :class:`CollisionShapes` arrays) are placed by the link frames ``M``
    (n, 4, 4) (table frame); body shapes (``body_*``) are in the table frame.  For the C links found,
    rows 0…C−1 of the outputs: ``wk`` moved-by counts (frame + 1), ``wd`` distances (m), ``wP`` the
    point on the arm (3,), ``wN`` the unit normal body → arm, ``wlocal`` the arm point in its link
    frame, ``wbody`` the point on the body (``wP − wd wN``); ``world`` is scratch (≥ arm vertices, 3).
    Returns C, or −1 if a pair's cores overlap (penetration deeper than the swept radii: ask pybullet).
    """
    S = arm_link.shape[0]
    V = arm_vertices.shape[0]
    for s in range(S):                      # arm cores and their centroids in the table frame
        T = M[arm_frame[s]]
        for v in range(arm_start[s], arm_start[s + 1]):
            for r in range(3):
                world[v, r] = T[r, 0] * arm_vertices[v, 0] + T[r, 1] * arm_vertices[v, 1] \
                    + T[r, 2] * arm_vertices[v, 2] + T[r, 3]
        for r in range(3):
            world[V + s, r] = T[r, 0] * arm_center[s, 0] + T[r, 1] * arm_center[s, 1] \
                + T[r, 2] * arm_center[s, 2] + T[r, 3]
    pa = np.empty(3)
    pb = np.empty(3)
    v0 = np.empty(3)
    C = 0
    for li in range(links.shape[0]):
        best = np.inf
        found = False
        for s in range(arm_link.shape[0]):
            if arm_link[s] != links[li]:
                continue
            a0, a1 = arm_start[s], arm_start[s + 1]
            for b in range(body_radius.shape[0]):
                b0, b1 = body_start[b], body_start[b + 1]
                gap = 0.0
                for r in range(3):
                    v0[r] = world[V + s, r] - body_center[b, r]
                    gap += v0[r] * v0[r]
                gap = math.sqrt(gap) - arm_bound[s] - body_bound[b] - arm_radius[s] - body_radius[b]
                if gap >= reach or gap >= best:     # a lower bound of the distance
                    continue
                dc = core_distance(world, a0, a1, body_vertices, b0, b1, v0, pa, pb, scratch, iscratch)
                if dc < 0.0:
                    return -1
                d = dc - arm_radius[s] - body_radius[b]
                if d < reach and d < best:
                    best = d
                    found = True
                    f = arm_frame[s]
                    wk[C] = f + 1
                    wd[C] = d
                    for r in range(3):
                        n = (pa[r] - pb[r]) / dc
                        wN[C, r] = n
                        wP[C, r] = pa[r] - arm_radius[s] * n
        if found:
            T = M[wk[C] - 1]
            for r in range(3):
                wlocal[C, r] = T[0, r] * (wP[C, 0] - T[0, 3]) + T[1, r] * (wP[C, 1] - T[1, 3]) \
                    + T[2, r] * (wP[C, 2] - T[2, 3])
                wbody[C, r] = wP[C, r] - wd[C] * wN[C, r]
            C += 1
    return C
