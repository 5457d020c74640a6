"""The compiled delete-one-block refits (held_out_refits) against refits of the kept rows' copies."""
import numpy as np

from mocap.fusion import held_out_refits


def _reference(A, y, k, blocks, c):
    """Each block left out: two huber_lstsq fits on copies of the kept rows (the code before the kernel)."""
    return held_out_refits(A, y, k, blocks, c, compiled=False)


def _problem(rng, T=300, n=7):
    A = rng.normal(size=(T, 3, n)) * np.array([1e-3, 1.0, 30.0, 1.0, 5.0, 0.1, 1.0])[:n]   # unequal column scales
    x_true = rng.normal(size=n)
    y = A @ x_true + 0.01 * rng.normal(size=(T, 3))
    out = rng.choice(T, T // 10, replace=False)
    y[out] += rng.normal(scale=1.0, size=(len(out), 3))                  # outliers: Huber weights below 1
    return A, y


def test_compiled_refits_equal_refits_of_copies():
    rng = np.random.default_rng(3)
    for T, k, blocks in ((300, 3, 20), (157, 2, 12), (412, 4, 40)):
        A, y = _problem(rng, T)
        c = 0.05
        xs, gain = held_out_refits(A, y, k, blocks, c)
        xs_ref, gain_ref = _reference(A, y, k, blocks, c)
        np.testing.assert_allclose(xs, xs_ref, rtol=1e-10, atol=1e-12 * np.abs(xs_ref).max())
        np.testing.assert_allclose(gain, gain_ref, rtol=1e-9, atol=1e-12 * np.abs(gain_ref).max())


def test_a_block_the_kernel_cannot_fit_is_refitted_from_copies():
    rng = np.random.default_rng(4)
    A, y = _problem(rng, 200)
    A[:, :, 4] = 0.0
    A[:20, :, 4] = rng.normal(size=(20, 3))      # only the first block sees column 4: left out, it is zero
    xs, gain = held_out_refits(A, y, 3, 10, 0.05)
    xs_ref, gain_ref = _reference(A, y, 3, 10, 0.05)
    assert np.isfinite(xs).all() and np.isfinite(gain).all()
    np.testing.assert_allclose(xs, xs_ref, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(gain, gain_ref, rtol=1e-9, atol=1e-15)
