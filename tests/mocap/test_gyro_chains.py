"""The gyro scale's chains of frame pairs (compiled products) against the numpy quaternion products."""
import numpy as np

from mocap.base import rotations as quat
from mocap.fusion import frame_pair_chains


def _reference(th_opt, th_gyro, h, index, length):
    """The chains by mocap.base.rotations' batched products (the code before the kernel)."""
    P = len(h)
    starts = np.flatnonzero(index[length - 1:] - index[:P - length + 1] == length - 1)
    n = len(starts)
    A = np.zeros((n, 3, 12))
    after = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
    opt = after.copy()
    for c in range(length - 1, -1, -1):
        k = starts + c
        Ra = np.swapaxes(quat.to_matrix(quat.multiply(quat.exp(0.5 * th_gyro[k]), after)), 1, 2)
        A[:, :, :9] += np.einsum("nij,nl->nijl", Ra, th_gyro[k]).reshape(n, 3, 9)
        A[:, :, 9:] += Ra * h[k][:, None, None]
        after = quat.multiply(quat.exp(th_gyro[k]), after)
        opt = quat.multiply(quat.exp(th_opt[k]), opt)
    return A, quat.log(quat.multiply(quat.conjugate(after), opt)), quat.log(after)


def test_chains_equal_the_numpy_products_bit_for_bit():
    rng = np.random.default_rng(7)
    P = 400
    th_gyro = rng.normal(scale=0.2, size=(P, 3))
    th_gyro[::37] *= 1e-6                                  # nearly still pairs: exp's series branch
    th_opt = th_gyro + rng.normal(scale=0.01, size=(P, 3))
    h = rng.uniform(0.03, 0.04, P)
    index = np.cumsum(1 + (rng.random(P) < 0.02))         # a few breaks between consecutive pairs
    for length in (1, 5, 18):
        got, want = frame_pair_chains(th_opt, th_gyro, h, index, length), _reference(th_opt, th_gyro, h, index, length)
        assert len(got[0]) > 0
        for a, b in zip(got, want):
            assert np.array_equal(a, b)
