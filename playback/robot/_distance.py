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
Where the cores touch or overlap (deep penetration) it is minus their exact penetration depth less
both radii (:func:`core_penetration`, by the axes of the cores' faces and edge pairs; pybullet's EPA
on the swept shapes approximates the same depth); only where that answer is not unique (two equally
shallow directions, or face–face, face–edge or parallel-edge deepest features) does the query report
failure and the caller ask pybullet.  Frames: table frame, m.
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


def _unique_directions(D) -> np.ndarray:
    """Unit rows of ``D`` (K, 3), each kept once up to sign, shape (K', 3)."""
    out = []
    for d in np.asarray(D, dtype=float).reshape(-1, 3):
        d = d / np.linalg.norm(d)
        if all(np.linalg.norm(np.cross(d, e)) > 1e-9 for e in out):
            out.append(d)
    return np.array(out).reshape(-1, 3)


def _core(geometry: ET.Element) -> tuple[np.ndarray, float, np.ndarray, np.ndarray]:
    """Core of a URDF ``<geometry>`` in the collision frame: vertices (V, 3), the sweep radius (m),
    and the directions (unit, once up to sign) of the core's face normals (F, 3) and edges (E, 3)
    (none for a point, one edge for a segment), for :func:`core_penetration`."""
    g = geometry[0]
    axes3, none = np.eye(3), np.zeros((0, 3))
    if g.tag == "box":
        h = np.array([float(x) for x in g.get("size").split()]) / 2.0 - MARGIN
        corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float)
        return corners * h, MARGIN, axes3, axes3
    if g.tag == "sphere":
        return np.zeros((1, 3)), float(g.get("radius")), none, none
    if g.tag == "capsule":
        half = float(g.get("length")) / 2.0
        return np.array([[0.0, 0.0, -half], [0.0, 0.0, half]]), float(g.get("radius")), none, axes3[2:]
    if g.tag == "cylinder":
        r, half = float(g.get("radius")), float(g.get("length")) / 2.0
        a = 2.0 * np.pi * np.arange(CYLINDER_POINTS) / CYLINDER_POINTS
        ring = np.stack([r * np.sin(a), r * np.cos(a)], axis=1)
        side = np.column_stack([np.roll(ring, -1, axis=0) - ring, np.zeros(len(a))])   # cap edges
        faces = np.vstack([axes3[2:], np.cross(side, axes3[2])])                     # caps, sides
        return (np.vstack([np.column_stack([ring, np.full(len(a), z)]) for z in (half, -half)]), MARGIN,
                _unique_directions(faces), _unique_directions(np.vstack([axes3[2:], side])))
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
    axis_start : ndarray, shape (S + 1,)
        Shape s has the directions ``axes[axis_start[s]:axis_start[s+1]]``: first its ``faces[s]``
        face normals, then its edge directions (:func:`core_penetration`).
    faces : ndarray, shape (S,)
        Number of face normals of each shape.
    axes : ndarray, shape (D, 3)
        Unit face normals and edge directions of the cores, in the shapes' frames.
    """

    link: np.ndarray
    frame: np.ndarray
    start: np.ndarray
    vertices: np.ndarray
    radius: np.ndarray
    center: np.ndarray
    bound: np.ndarray
    axis_start: np.ndarray
    faces: np.ndarray
    axes: np.ndarray

    @classmethod
    def from_urdf(cls, path, links) -> "CollisionShapes":
        """The ``<collision>`` shapes of ``links`` {pybullet link index: (URDF link name, frame index,
        link frame (4, 4) in that frame)}, in the order given."""
        root = ET.parse(path).getroot()
        by_name = {el.get("name"): el for el in root.findall("link")}
        link, frame, verts, radius, center, bound, faces, axes = [], [], [], [], [], [], [], []
        for index, (name, f, T_link) in links.items():
            for col in by_name[name].findall("collision"):
                V, r, F, E = _core(col.find("geometry"))
                T = T_link @ _origin(col.find("origin"))
                V = V @ T[:3, :3].T + T[:3, 3]
                link.append(index)
                frame.append(f)
                verts.append(V)
                radius.append(r)
                center.append(V.mean(axis=0))
                bound.append(float(np.linalg.norm(V - center[-1], axis=1).max()))
                faces.append(len(F))
                axes.append(np.vstack([F, E]) @ T[:3, :3].T)
        start = np.concatenate([[0], np.cumsum([len(v) for v in verts])]).astype(np.int64)
        axis_start = np.concatenate([[0], np.cumsum([len(a) for a in axes])]).astype(np.int64)
        return cls(np.array(link, dtype=np.int64), np.array(frame, dtype=np.int64), start, np.vstack(verts),
                   np.array(radius), np.array(center), np.array(bound), axis_start,
                   np.array(faces, dtype=np.int64), np.vstack(axes).reshape(-1, 3))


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


# ----------------------------------------------------------------------------- penetration
PENETRATION_TIE = 1e-7
"""Two penetration directions whose depths are this close (m) are a tie: the answer is not unique."""
FEATURE_TOL = 1e-9
"""Vertices this close (m) to a support plane belong to the supporting feature."""


@njit(cache=True)
def _axis_overlap(VA, a0, a1, VB, b0, b1, nx, ny, nz):
    """Overlap (m) of the projections of VA[a0:a1] and VB[b0:b1] on the unit axis (nx, ny, nz) and
    its sign s: the hulls overlap by ``max A·sn − min B·sn`` along ``s n`` (s = ±1, the smaller)."""
    amax = bmax = -np.inf
    amin = bmin = np.inf
    for i in range(a0, a1):
        p = VA[i, 0] * nx + VA[i, 1] * ny + VA[i, 2] * nz
        amax, amin = max(amax, p), min(amin, p)
    for i in range(b0, b1):
        p = VB[i, 0] * nx + VB[i, 1] * ny + VB[i, 2] * nz
        bmax, bmin = max(bmax, p), min(bmin, p)
    if amax - bmin <= bmax - amin:
        return amax - bmin, 1.0
    return bmax - amin, -1.0


@njit(cache=True)
def _candidate(k, AA, fa0, fa1, fa2, AB, fb0, fb1, fb2, n):
    """Candidate axis k of :func:`core_penetration` into ``n`` (3,): the face normals of A, those of
    B, then the (normalised) cross products of an edge of A and one of B; False if parallel edges."""
    nfa, nfb, neb = fa1 - fa0, fb1 - fb0, fb2 - fb1
    if k < nfa:
        n[:] = AA[fa0 + k]
        return True
    if k < nfa + nfb:
        n[:] = AB[fb0 + k - nfa]
        return True
    i, j = divmod(k - nfa - nfb, neb)
    u, v = AA[fa1 + i], AB[fb1 + j]
    n[0] = u[1] * v[2] - u[2] * v[1]
    n[1] = u[2] * v[0] - u[0] * v[2]
    n[2] = u[0] * v[1] - u[1] * v[0]
    nn = math.sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2])
    if nn < 1e-12:
        return False
    n /= nn
    return True


@njit(cache=True)
def _feature(V, a, b, nx, ny, nz, top, sign, idx):
    """Vertices of V[a:b] within :data:`FEATURE_TOL` of the support plane ``sign · V·n = top``: their
    count, the first two indices into ``idx`` (2,)."""
    c = 0
    for i in range(a, b):
        if sign * (V[i, 0] * nx + V[i, 1] * ny + V[i, 2] * nz) >= top - FEATURE_TOL:
            if c < 2:
                idx[c] = i
            c += 1
    return c


@njit(cache=True)
def core_penetration(VA, a0, a1, AA, fa0, fa1, fa2, VB, b0, b1, AB, fb0, fb1, fb2, pa, pb, nrm, n, idx):
    """Penetration depth (m) of the overlapping convex hulls of VA[a0:a1] and VB[b0:b1], exactly:
    the smallest overlap of their projections over the axes that can be a face normal of their
    Minkowski difference (the face normals AA[fa0:fa1], AB[fb0:fb1] and the cross products of the
    edge directions AA[fa1:fa2], AB[fb1:fb2]; any other axis overlaps no less).

    Writes the deepest points ``pa`` (in A) and ``pb`` (in B), ``pa − pb = depth · (−nrm)``, and
    ``nrm`` (3,) the unit direction B → A that separates them fastest.  Returns −1.0 where the answer
    is not unique (another axis within :data:`PENETRATION_TIE`, or the deepest features are two faces,
    a face and an edge, or parallel edges).  Scratch: ``n`` (3,) float, ``idx`` (2,) int.
    """
    K = (fa1 - fa0) + (fb1 - fb0) + (fa2 - fa1) * (fb2 - fb1)
    best, bk, bs = np.inf, -1, 1.0
    for k in range(K):
        if _candidate(k, AA, fa0, fa1, fa2, AB, fb0, fb1, fb2, n):
            h, s = _axis_overlap(VA, a0, a1, VB, b0, b1, n[0], n[1], n[2])
            if h < best:
                best, bk, bs = h, k, s
    if bk < 0:
        return -1.0
    _candidate(bk, AA, fa0, fa1, fa2, AB, fb0, fb1, fb2, nrm)
    nrm *= bs                                   # for now the axis A → B along which they overlap least
    for k in range(K):                          # a tie: a different axis as shallow
        if k != bk and _candidate(k, AA, fa0, fa1, fa2, AB, fb0, fb1, fb2, n):
            h, s = _axis_overlap(VA, a0, a1, VB, b0, b1, n[0], n[1], n[2])
            if h <= best + PENETRATION_TIE and s * (n[0] * nrm[0] + n[1] * nrm[1] + n[2] * nrm[2]) < 1.0 - 1e-9:
                return -1.0
    nx, ny, nz = nrm[0], nrm[1], nrm[2]
    top = -np.inf
    for i in range(a0, a1):
        top = max(top, VA[i, 0] * nx + VA[i, 1] * ny + VA[i, 2] * nz)
    na = _feature(VA, a0, a1, nx, ny, nz, top, 1.0, idx)
    ia0, ia1 = idx[0], idx[1]
    top = -np.inf
    for i in range(b0, b1):
        top = max(top, -(VB[i, 0] * nx + VB[i, 1] * ny + VB[i, 2] * nz))
    nb = _feature(VB, b0, b1, nx, ny, nz, top, -1.0, idx)
    if na == 1:
        for r in range(3):
            pa[r] = VA[ia0, r]
            pb[r] = pa[r] - best * nrm[r]
    elif nb == 1:
        for r in range(3):
            pb[r] = VB[idx[0], r]
            pa[r] = pb[r] + best * nrm[r]
    elif na != 2 or nb != 2 or not _edge_edge(VA, ia0, ia1, VB, idx[0], idx[1], pa, pb):
        return -1.0
    err = 0.0
    for r in range(3):
        err += (pa[r] - pb[r] - best * nrm[r]) ** 2
        nrm[r] = -nrm[r]
    if err > PENETRATION_TIE * PENETRATION_TIE:
        return -1.0
    return max(best, 0.0)


@njit(cache=True)
def _edge_edge(VA, i0, i1, VB, j0, j1, pa, pb):
    """Closest points ``pa`` on the segment VA[i0]VA[i1] and ``pb`` on VB[j0]VB[j1] of their lines;
    False if the lines are parallel or a point falls outside its segment."""
    a = b = e = c = f = 0.0
    for r in range(3):
        d1, d2, w = VA[i1, r] - VA[i0, r], VB[j1, r] - VB[j0, r], VA[i0, r] - VB[j0, r]
        a += d1 * d1
        b += d1 * d2
        e += d2 * d2
        c += d1 * w
        f += d2 * w
    den = a * e - b * b
    if den <= 1e-12 * a * e:
        return False
    s, t = (b * f - c * e) / den, (a * f - b * c) / den
    if min(s, t) < -1e-9 or max(s, t) > 1.0 + 1e-9:
        return False
    for r in range(3):
        pa[r] = VA[i0, r] + s * (VA[i1, r] - VA[i0, r])
        pb[r] = VB[j0, r] + t * (VB[j1, r] - VB[j0, r])
    return True


def gjk_scratch() -> tuple[np.ndarray, np.ndarray]:
    """Scratch arrays of :func:`core_distance`: floats (18, 4) and ints (3, 4)."""
    return np.zeros((18, 4)), np.zeros((3, 4), dtype=np.int64)


@njit(cache=True)
def body_witnesses(M, arm_link, arm_frame, arm_start, arm_vertices, arm_radius, arm_center, arm_bound, links,
                   body_start, body_vertices, body_radius, body_center, body_bound, reach, wk, wlocal, wN, wbody,
                   wd, wP, world, scratch, iscratch, arm_axis_start, arm_faces, arm_axes, body_axis_start, body_faces,
                   body_axes):
    """The nearest body point of each arm link (``links`` (L,), pybullet indices) within ``reach``
    (m), as :meth:`~playback.robot.Arm.body_contacts` gives them, and their witness points.

    Arm shapes (``arm_*``, :class:`CollisionShapes` arrays) are placed by the link frames ``M``
    (n, 4, 4) (table frame); body shapes (``body_*``) are in the table frame.  For the C links found,
    rows 0…C−1 of the outputs: ``wk`` moved-by counts (frame + 1), ``wd`` distances (m), ``wP`` the
    point on the arm (3,), ``wN`` the unit normal body → arm, ``wlocal`` the arm point in its link
    frame, ``wbody`` the point on the body (``wP − wd wN``); ``world`` is scratch (≥ arm vertices +
    shapes + axes, 3).  Where a pair's cores overlap (penetration deeper than the swept radii) the
    depth is :func:`core_penetration`'s.  Returns C, or −1 if that answer is not unique (ask pybullet).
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
    nrm = np.empty(3)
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
                if dc < 0.0:                        # overlapping cores: minus the penetration depth
                    x0, x1 = V + S + arm_axis_start[s], V + S + arm_axis_start[s + 1]
                    T = M[arm_frame[s]]             # the shape's axes in the table frame
                    for v in range(x0, x1):
                        for r in range(3):
                            world[v, r] = T[r, 0] * arm_axes[v - V - S, 0] + T[r, 1] * arm_axes[v - V - S, 1] \
                                + T[r, 2] * arm_axes[v - V - S, 2]
                    y0, y1 = body_axis_start[b], body_axis_start[b + 1]
                    dc = -core_penetration(world, a0, a1, world, x0, x0 + arm_faces[s], x1, body_vertices, b0, b1,
                                           body_axes, y0, y0 + body_faces[b], y1, pa, pb, nrm, scratch[16, :3],
                                           iscratch[2, :2])
                    if dc > 0.0:
                        return -1
                else:
                    for r in range(3):
                        nrm[r] = (pa[r] - pb[r]) / dc
                d = dc - arm_radius[s] - body_radius[b]
                if d < reach and d < best:
                    best = d
                    found = True
                    f = arm_frame[s]
                    wk[C] = f + 1
                    wd[C] = d
                    for r in range(3):
                        wN[C, r] = nrm[r]
                        wP[C, r] = pa[r] - arm_radius[s] * nrm[r]
        if found:
            T = M[wk[C] - 1]
            for r in range(3):
                wlocal[C, r] = T[0, r] * (wP[C, 0] - T[0, 3]) + T[1, r] * (wP[C, 1] - T[1, 3]) \
                    + T[2, r] * (wP[C, 2] - T[2, 3])
                wbody[C, r] = wP[C, r] - wd[C] * wN[C, r]
            C += 1
    return C
