"""The compiled arm–body distances (GJK on pybullet's collision shapes) against pybullet itself."""
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from playback.robot import CollisionShapes, IKController, core_distance, gjk_scratch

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
        if C < 0:           # cores overlap (arm deep in the body): pybullet answers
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
    assert compared > 500 and overlaps < 200
    assert max(errors) <= 5e-5 and np.median(errors) <= 1e-12
    assert np.percentile(normals, 99) <= 2e-3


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
