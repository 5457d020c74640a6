"""The compiled arm–body distances (GJK on pybullet's collision shapes) against pybullet itself."""
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from playback.robot import CollisionShapes, IKController, core_distance, core_penetration, gjk_scratch

from tests.helpers.examples import examples, full_in_slow


def _witness_buffers(n=4):
    return (np.empty(n, dtype=np.int64), np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3)), np.empty(n),
            np.empty((n, 3)))


@full_in_slow
@settings(max_examples=examples(200, fast=60), deadline=None)
@given(st.integers(0, 100_000), st.integers(1, 12), st.integers(1, 12), st.floats(0.0, 3.0))
def test_gjk_finds_the_closest_points_of_two_polytopes(seed, na, nb, shift):
    """Distance and witness points are optimal: the points lie in their hulls (by construction) and
    the slab normal to pa − pb separates the hulls (the dual certificate), to rounding."""
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(na, 3)) * rng.uniform(0.01, 0.3, 3) + [shift, 0.0, 0.0]
    B = rng.normal(size=(nb, 3)) * rng.uniform(0.01, 0.3, 3)
    pa, pb = np.empty(3), np.empty(3)
    d = core_distance(A, 0, na, B, 0, nb, A.mean(0) - B.mean(0), pa, pb, *gjk_scratch())
    if d < 0:               # touching / overlapping hulls: the slab through the origin cannot separate
        return
    assert d == pytest.approx(np.linalg.norm(pa - pb), rel=1e-14, abs=1e-15)
    n = (pa - pb) / d
    assert (A @ n).min() - (B @ n).max() >= d - 1e-12
    assert (A @ n).min() >= pa @ n - 1e-12 and (B @ n).max() <= pb @ n + 1e-12


def test_gjk_point_to_box_and_overlap():
    box = np.array([[x, y, z] for x in (-1, 1) for y in (-2, 2) for z in (-3, 3)], dtype=float)
    pa, pb = np.empty(3), np.empty(3)
    point = np.array([[4.0, 5.0, 0.5]])
    d = core_distance(point, 0, 1, box, 0, 8, point[0], pa, pb, *gjk_scratch())
    assert d == pytest.approx(np.hypot(3.0, 3.0), abs=1e-14)
    assert np.allclose(pb, [1.0, 2.0, 0.5], atol=1e-14)
    inside = np.array([[0.2, 0.1, 0.0]])
    assert core_distance(inside, 0, 1, box, 0, 8, inside[0], pa, pb, *gjk_scratch()) == -1.0


def _hull_axes(V):
    """Face normals and edge directions of the hull of V (with the triangulation's inner edges: any
    extra axis is allowed), stacked, and the number of face normals."""
    from scipy.spatial import ConvexHull
    h = ConvexHull(V)
    E = np.array([V[a] - V[b] for s in h.simplices for a, b in ((s[0], s[1]), (s[1], s[2]), (s[0], s[2]))])
    return np.vstack([h.equations[:, :3], E / np.linalg.norm(E, axis=1)[:, None]]), len(h.equations)


@full_in_slow
@settings(max_examples=examples(200, fast=40), deadline=None)
@given(st.integers(0, 100_000), st.integers(4, 12), st.integers(4, 12))
def test_penetration_depth_of_two_polytopes_is_exact(seed, na, nb):
    """Overlapping hulls: moving A by the depth along the normal makes them touch (1 µm more
    separates them along it, 1 µm less leaves them overlapping), no direction of 2000 random ones
    needs less, and the deepest points differ by exactly the depth along the normal."""
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(na, 3)) * rng.uniform(0.05, 0.3, 3)
    B = rng.normal(size=(nb, 3)) * rng.uniform(0.05, 0.3, 3) + rng.normal(size=3) * 0.1
    pa, pb = np.empty(3), np.empty(3)
    if core_distance(A, 0, na, B, 0, nb, A.mean(0) - B.mean(0), pa, pb, *gjk_scratch()) >= 0:
        return
    (XA, fa), (XB, fb) = _hull_axes(A), _hull_axes(B)
    nrm = np.empty(3)
    d = core_penetration(A, 0, na, XA, 0, fa, len(XA), B, 0, nb, XB, 0, fb, len(XB), pa, pb, nrm, np.empty(3),
                         np.zeros(2, dtype=np.int64))
    if d < 0:               # not unique (a tie or a face–face contact): left to pybullet
        return
    assert np.linalg.norm(nrm) == pytest.approx(1.0, abs=1e-12)
    assert np.allclose(pa - pb, -d * nrm, atol=1e-12)
    assert (A @ -nrm).max() == pytest.approx(pa @ -nrm, abs=1e-12)
    assert (B @ -nrm).min() == pytest.approx(pb @ -nrm, abs=1e-12)
    D = rng.normal(size=(2000, 3))
    D /= np.linalg.norm(D, axis=1)[:, None]
    PA, PB = A @ D.T, B @ D.T
    assert d <= np.minimum(PA.max(0) - PB.min(0), PB.max(0) - PA.min(0)).min() + 1e-12
    S = A + (d + 1e-6) * nrm            # apart along the normal (GJK is unreliable 1 µm from touching)
    assert (S @ nrm).min() - (B @ nrm).max() == pytest.approx(1e-6, abs=1e-12)
    S = A + (d - 1e-6) * nrm            # not apart along any axis: GJK finds no separation
    assert core_distance(S, 0, na, B, 0, nb, nrm, np.empty(3), np.empty(3), *gjk_scratch()) < 0


def test_penetration_of_a_point_in_a_box_and_a_tie():
    """A point inside a box: the depth is that to the nearest face, the normal out of it; at the
    centre of a cube every face is as near: no unique answer (−1)."""
    box = np.array([[x, y, z] for x in (-1, 1) for y in (-2, 2) for z in (-3, 3)], dtype=float)
    axes = np.vstack([np.eye(3), np.eye(3)])
    pa, pb, nrm = np.empty(3), np.empty(3), np.empty(3)
    scratch = (np.empty(3), np.zeros(2, dtype=np.int64))
    point = np.array([[0.7, 0.5, -1.0]])
    d = core_penetration(point, 0, 1, axes, 0, 0, 0, box, 0, 8, axes, 0, 3, 6, pa, pb, nrm, *scratch)
    assert d == pytest.approx(0.3, abs=1e-15)
    assert np.allclose(nrm, [1.0, 0.0, 0.0]) and np.allclose(pb, [1.0, 0.5, -1.0], atol=1e-15)
    cube = box / [1, 2, 3]
    assert core_penetration(np.zeros((1, 3)), 0, 1, axes, 0, 0, 0, cube, 0, 8, axes, 0, 3, 6, pa, pb, nrm,
                            *scratch) == -1.0


def test_compiled_body_distances_equal_pybullets(arm):
    """Over random postures, the compiled query finds the links pybullet finds, at its distances
    (within 50 µm: pybullet's own GJK tolerance on the polyhedral hand, paddle and base shapes;
    1e-15 m for the capsules) and normals; the witness points are consistent with them."""
    rng = np.random.default_rng(0)
    reach = 0.21
    out = _witness_buffers()
    errors, normals, compared, overlaps = [], [], 0, 0
    for q in rng.uniform(arm.lower, arm.upper, size=(600, 7)):
        C = arm.body_witnesses(arm.link_transforms(q), reach, out)
        pb = arm.body_contacts(q, reach)
        if C < 0:           # a penetration without a unique answer (a tie): pybullet answers
            overlaps += 1
            assert min(c[0] for c in pb) < 0.0
            continue
        k, local, N, body, d, P = (a[:C] for a in out)
        ours = {int(kk): i for i, kk in enumerate(k)}
        theirs = {arm.moved_by(c[1]): c for c in pb}
        # the same links, up to pairs within 1 mm of the reach (pybullet's cut-off differs there)
        assert {kk for kk in ours if d[ours[kk]] < reach - 1e-3} <= set(theirs)
        assert {kk for kk, c in theirs.items() if c[0] < reach - 1e-3} <= set(ours)
        for kk, c in theirs.items():
            if kk not in ours:
                continue
            i = ours[kk]
            compared += 1
            errors.append(abs(d[i] - c[0]))
            normals.append(np.linalg.norm(N[i] - c[3]))
            assert np.linalg.norm(N[i]) == pytest.approx(1.0, abs=1e-12)
            assert N[i] @ (P[i] - body[i]) == pytest.approx(d[i], abs=1e-12)
    assert compared > 500 and overlaps <= 3      # (before the penetration depth: every deep posture)
    assert max(errors) <= 5e-5 and np.median(errors) <= 1e-12
    assert np.percentile(normals, 99) <= 2e-3


def test_compiled_penetrations_equal_pybullets(arm):
    """Deep penetrations (the hand's and paddle's cores inside the torso's or base's: deeper than
    their 1 mm margins) over random postures, each arm link queried alone: the compiled depth,
    normal and point are pybullet's (exact for boxes; within pybullet's EPA tolerance, 50 µm and
    2e-3, where the paddle or the base, 32-sided hulls, take part; the point as deep along the
    normal within 50 µm) and every query has an answer."""
    rng = np.random.default_rng(1)
    reach, out, full = 0.21, _witness_buffers(), arm.shape_arrays
    names = {i: n for n, i in arm._link_index.items()}
    rows = []
    try:
        for q in rng.uniform(arm.lower, arm.upper, size=(800, 7)):
            M = arm.link_transforms(q)
            arm.set_joints(q)
            for a in (arm._link_index["r_hand"], arm.paddle_index):
                arm.shape_arrays = full[:7] + (np.array([a]),) + full[8:]
                C = arm.body_witnesses(M, reach, out)
                assert C >= 0
                got = [(r[8], r[5], r[7], names[b]) for b in arm.body_link_indices
                       for r in arm.pybullet.getClosestPoints(arm.body, arm.body, reach, linkIndexA=a, linkIndexB=b,
                                                              physicsClientId=arm.client)]
                if C and got:
                    d, point, normal, b = min(got, key=lambda r: r[0])
                    if d < -0.003 and b in ("torso", "base"):
                        rows.append((abs(out[4][0] - d), np.linalg.norm(out[2][0] - normal),
                                     np.linalg.norm(out[5][0] - point), names[a] == "r_hand" and b == "torso",
                                     abs(out[2][0] @ (out[5][0] - point))))
    finally:
        arm.shape_arrays = full
    e = np.array(rows)
    boxes = e[e[:, 3] == 1]
    assert len(e) >= 40 and len(boxes) >= 10
    assert e[:, 0].max() <= 5e-5 and e[:, 1].max() <= 2e-3 and e[:, 4].max() <= 5e-5
    # the points within 50 µm, but where the deepest feature is nearly flat (a hull's face almost
    # parallel to the box's): there pybullet's EPA picks another point of it, as deep (above)
    assert np.percentile(e[:, 2], 90) <= 5e-5 and (e[:, 2] > 5e-5).mean() <= 0.05
    assert boxes[:, 0].max() <= 1e-9 and boxes[:, 1].max() <= 1e-9 and boxes[:, 2].max() <= 1e-6


def test_tracking_into_the_body_needs_no_pybullet_query(arm, near_body_stroke):
    """A stroke into the body: with compiled distances the loop answers every body query itself
    (pybullet's getClosestPoints never called) and the joints are those of the same loop with
    pybullet queries within 1e-5 rad."""
    target = near_body_stroke(0.6)
    pybullet = IKController(arm, "full")
    pybullet.weighting.body.distances = "pybullet"
    b = pybullet.track(target)
    calls = []
    contacts = arm.body_contacts
    arm.body_contacts = lambda *a, **k: calls.append(1) or contacts(*a, **k)
    try:
        a = IKController(arm, "full").track(target)
    finally:
        del arm.body_contacts
    assert np.nanmin(b.body_distance) < -0.01 and not calls
    assert np.abs(a.q - b.q).max() <= 1e-5
    assert np.abs(a.body_distance - b.body_distance).max() <= 5e-5


def test_tracking_with_compiled_distances_matches_pybullet_distances(arm, near_body_stroke):
    """The full weighting with compiled distances against the same loop with pybullet queries (the
    code before): on a stroke passing 3 mm from the body the joints agree within 1e-5 rad and the
    tracking error is the same."""
    target = near_body_stroke(0.35)
    compiled = IKController(arm, "full")
    pybullet = IKController(arm, "full")
    pybullet.weighting.body.distances = "pybullet"
    a, b = compiled.track(target), pybullet.track(target)
    assert np.nanmin(a.body_distance) < 0.01
    assert np.abs(a.q - b.q).max() <= 1e-5
    assert np.abs(a.body_distance - b.body_distance).max() <= 5e-5
    err = lambda r: np.linalg.norm(r.p - target.p, axis=1).max()  # noqa: E731
    assert err(a) == pytest.approx(err(b), rel=1e-3, abs=1e-9)
    assert pybullet.weighting.body.queries_ == compiled.weighting.body.queries_


def test_body_distance_compiled_and_pybullet(arm):
    """Arm.body_distance from the compiled shapes equals pybullet's, at given joints and at pybullet's
    current state (q=None), within pybullet's 50 µm."""
    rng = np.random.default_rng(4)
    for q in rng.uniform(arm.lower, arm.upper, size=(40, 7)):
        exact = arm.body_distance(q, 0.5, distances="pybullet")         # also places the model at q
        assert arm.body_distance(q, 0.5) == pytest.approx(exact, abs=5e-5)
        assert arm.body_distance(None, 0.5) == pytest.approx(exact, abs=5e-5)
    with pytest.raises(ValueError):
        arm.body_distance(q, 0.5, distances="nonsense")


def test_unmodelled_geometry_falls_back_to_pybullet(arm, near_body_stroke, tmp_path):
    """A collision geometry the compiled distances do not model (a mesh) is refused by the shape
    builder; an arm without compiled shapes answers every body query by pybullet, in the loop too."""
    urdf = tmp_path / "mesh.urdf"
    urdf.write_text('<robot name="r"><link name="a"><collision><geometry><mesh filename="a.stl"/></geometry>'
                    '</collision></link></robot>')
    with pytest.raises(ValueError, match="mesh"):
        CollisionShapes.from_urdf(urdf, {0: ("a", -1, np.eye(4))})
    bare = arm.clone()
    try:
        bare.shape_arrays = None
        q = np.array([0.3, 0.05, 1.2, 1.3, 0.0, 0.8, 0.0])
        assert bare.body_witnesses(bare.link_transforms(q), 0.3, _witness_buffers()) == -1
        assert bare.body_distance(q, 0.5) == arm.body_distance(q, 0.5, distances="pybullet")
        target = near_body_stroke(0.35)
        via_pybullet = IKController(arm, "full")
        via_pybullet.weighting.body.distances = "pybullet"
        assert np.array_equal(IKController(bare, "full").track(target).q, via_pybullet.track(target).q)
    finally:
        bare.close()
