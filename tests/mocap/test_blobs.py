"""IR blob detection: sub-pixel centroids, shape filters, dynamic window, strokelab detect."""
import numpy as np
import pandas as pd
import pytest

from mocap.optical import BlobDetector, BlobTracker, adaptive_threshold, check_image, detect_blobs
from mocap.base import InputError


def render(uv, size=(480, 640), sigma=1.2, peak=200.0, bg=15.0, noise=2.0, seed=0, extra=None):
    """Gaussian spots (intensity centroid = uv) on a noisy dark background, uint8."""
    H, W = size
    img = np.full(size, float(bg))
    yy, xx = np.mgrid[0:H, 0:W]
    for u, v in np.asarray(uv, dtype=float).reshape(-1, 2):
        img += peak * np.exp(-((xx - u) ** 2 + (yy - v) ** 2) / (2 * sigma ** 2))
    if extra is not None:
        img = np.maximum(img, extra)
    img += np.random.default_rng(seed).normal(0, noise, size)
    return np.clip(np.round(img), 0, 255).astype(np.uint8)


def _match(found, truth):
    d = np.linalg.norm(found[:, None] - truth[None], axis=-1)
    return d.min(0)


def test_subpixel_centroids():
    rng = np.random.default_rng(1)
    truth = rng.uniform([20, 20], [620, 460], (8, 2))
    b = detect_blobs(render(truth))
    assert len(b) == 8
    assert _match(b.uv, truth).max() < 0.05
    assert (b.roundness > 0.6).all() and (b.roundness <= 1).all()


def test_shape_filters_reject_streaks_and_large_glare():
    H, W = 480, 640
    extra = np.zeros((H, W))
    extra[100, 50:120] = 220                      # a thin streak (a reflection off an edge)
    extra[300:340, 400:440] = 220                 # a large glare patch
    truth = np.array([[200.3, 200.6], [500.2, 100.9]])
    b = BlobDetector(max_area=300, min_roundness=0.45).detect(render(truth, extra=extra))
    assert len(b) == 2 and _match(b.uv, truth).max() < 0.05


def test_adaptive_threshold_follows_background():
    dark = render([], bg=10, noise=1.5)
    bright = render([], bg=90, noise=4)
    assert adaptive_threshold(dark) == 40                        # the floor
    assert adaptive_threshold(bright) > 100
    spots = np.array([[100.0, 100.0], [300.0, 200.0]])
    b = detect_blobs(render(spots, bg=90, noise=4, peak=150))
    assert len(b) == 2


def test_bad_frames_raise_input_error():
    with pytest.raises(InputError, match="8-bit"):
        check_image(np.zeros((480, 640), np.uint16))
    with pytest.raises(InputError, match="one-channel"):
        check_image(np.zeros((480, 640, 3), np.uint8))
    with pytest.raises(InputError, match="size"):
        check_image(np.zeros((240, 320), np.uint8), 640, 480)
    with pytest.raises(InputError):
        detect_blobs(np.zeros((10, 10), float))


def test_dynamic_window_tracks_and_falls_back():
    start = np.array([[100.2, 120.7], [300.4, 200.1], [420.8, 330.3]])
    step = np.array([3.1, -1.7])
    frames = [render(start + k * step, seed=k) for k in range(20)]
    dyn, full = BlobTracker(expected=3), BlobTracker(dynamic=False)
    for k, f in enumerate(frames):
        a, b = dyn.detect(f), full.detect(f)
        truth = start + k * step
        assert len(a) == 3 and _match(a.uv, truth).max() < 0.05
        assert np.allclose(np.sort(a.uv, 0), np.sort(b.uv, 0))
    assert dyn.full_frames_ <= 3 and full.full_frames_ == 20
    # a marker jumps away (lost in its window) → the whole frame is searched and it is found again
    jumped = start + 19 * step
    jumped[0] = [600.0, 50.0]
    n = dyn.full_frames_
    b = dyn.detect(render(jumped))
    assert dyn.full_frames_ == n + 1 and _match(b.uv, jumped).max() < 0.05


def test_detect_command_end_to_end(tmp_path):
    from mocap.sim import render_frames, simulate_session
    from strokelab.cli import main

    rec = simulate_session(n_strokes=1, seed=2)
    src = tmp_path / "rec"
    rec.save(src, extra=lambda tmp: render_frames(rec, tmp, t_range=(0.0, 0.4)))
    before = sorted(p.name for p in src.rglob("*"))
    assert main(["detect", str(src), "--out", str(tmp_path / "out")]) == 0
    assert sorted(p.name for p in src.rglob("*")) == before       # the recording is untouched
    det = pd.read_csv(tmp_path / "out" / "markers.csv")
    assert list(det.columns) == ["t", "camera", "u", "v"]
    ref = rec.markers[rec.markers["t"] <= 0.4 + 1e-9].dropna()
    errs = []
    for (t, cam), g in ref.groupby(["t", "camera"], observed=True):
        h = det[(np.abs(det["t"] - t) < 1e-9) & (det["camera"] == cam)].dropna()
        d = np.hypot(h["u"].to_numpy()[None] - g["u"].to_numpy()[:, None], h["v"].to_numpy()[None] - g["v"].to_numpy()[:, None])
        errs.extend(d.min(1) if d.size else [np.inf] * len(g))
    errs = np.asarray(errs)
    assert np.mean(errs < 0.5) > 0.95
    assert main(["detect", str(src), "--out", str(src / "inside")]) == 2
    # a frame of the wrong size → one-line error, exit 2, nothing written
    import cv2
    png = next((src / "frames").rglob("*.png"))
    cv2.imwrite(str(png), np.zeros((10, 10), np.uint8))
    assert main(["detect", str(src), "--out", str(tmp_path / "out2")]) == 2
    assert not (tmp_path / "out2").exists()
