"""IR blob detection on camera frames.

The multi-threshold segmentation of Li et al. (2012, "Ping-pong robotics with high-speed vision
system") adapted to active IR markers: an intensity threshold
(fixed, or adaptive from the background level), connected components
(``cv2.connectedComponentsWithStats``), filters on area, radius and roundness
(``roundness = area / (π r²)``, ``r`` the enclosing radius), and the intensity-weighted sub-pixel
centroid of each accepted component (weights ``I − threshold``). :class:`BlobTracker` adds their
dynamic search window: once markers are found, the next frame is searched only in windows around
their predicted positions (previous position + frame-to-frame motion), falling back to the full
frame whenever a window loses its marker.

Pixel convention (OpenCV): ``u`` = column, ``v`` = row, pixel centres at integer coordinates.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import pandas as pd

from ..base import InputError
from ..io import read_frame


@dataclass
class Blobs:
    """Blobs of one image.

    Attributes
    ----------
    uv : ndarray, shape (N, 2)
        Intensity-weighted centroids (px).
    area : ndarray, shape (N,)
        Pixel count above threshold.
    radius : ndarray, shape (N,)
        Enclosing radius (px).
    roundness : ndarray, shape (N,)
        ``area / (π radius²)`` in (0, 1].
    peak : ndarray, shape (N,)
        Brightest pixel value.
    """

    uv: np.ndarray
    area: np.ndarray
    radius: np.ndarray
    roundness: np.ndarray
    peak: np.ndarray

    def __len__(self) -> int:
        return len(self.uv)

    @classmethod
    def empty(cls) -> "Blobs":
        z = np.zeros(0)
        return cls(np.zeros((0, 2)), z, z, z, z)

    @classmethod
    def concat(cls, parts) -> "Blobs":
        parts = [b for b in parts if len(b)]
        if not parts:
            return cls.empty()
        return cls(*(np.concatenate([getattr(b, k) for b in parts]) for k in ("uv", "area", "radius", "roundness", "peak")))

    def select(self, mask) -> "Blobs":
        return Blobs(self.uv[mask], self.area[mask], self.radius[mask], self.roundness[mask], self.peak[mask])


def check_image(image, width: int | None = None, height: int | None = None, source=None) -> np.ndarray:
    """Check an IR frame is a 2-D uint8 array (of the camera's size when given); raise InputError."""
    image = np.asarray(image)
    if image.dtype != np.uint8:
        raise InputError(f"frame must be 8-bit grayscale, got dtype {image.dtype}", file=source)
    if image.ndim != 2:
        raise InputError(f"frame must be one-channel (H, W), got shape {image.shape}", file=source)
    if width is not None and height is not None and image.shape != (height, width):
        raise InputError(f"frame size {image.shape[1]}x{image.shape[0]} does not match the camera ({width}x{height})",
                         file=source)
    return image


def adaptive_threshold(image: np.ndarray, k: float = 8.0, minimum: int = 40, step: int = 8) -> int:
    """Threshold from the background: median + ``k`` × MAD-σ of a subsampled image, at least ``minimum``."""
    h = np.bincount(image[::step, ::step].ravel(), minlength=256).astype(float)
    half = 0.5 * h.sum()
    med = float(np.searchsorted(np.cumsum(h), half))
    dev = np.abs(np.arange(256) - med)
    o = np.argsort(dev, kind="stable")
    mad = float(dev[o][np.searchsorted(np.cumsum(h[o]), half)]) * 1.4826
    return int(min(254, max(minimum, med + k * max(mad, 1.0))))


class BlobDetector:
    """Detect bright round blobs.

    Parameters
    ----------
    threshold : int or "adaptive"
        Fixed grey-level threshold (a pixel belongs to a blob if its value is above it), or
        ``"adaptive"`` (:func:`adaptive_threshold` per frame).
    min_area, max_area : float
        Area limits (px).
    min_radius, max_radius : float
        Enclosing-radius limits (px).
    min_roundness : float
        Smallest accepted ``area / (π r²)``.
    max_blobs : int
        At most this many blobs per image (the largest are kept).
    """

    def __init__(self, threshold="adaptive", min_area=2, max_area=600, min_radius=0.8, max_radius=20.0,
                 min_roundness=0.45, max_blobs=16):
        self.threshold = threshold
        self.min_area = min_area
        self.max_area = max_area
        self.min_radius = min_radius
        self.max_radius = max_radius
        self.min_roundness = min_roundness
        self.max_blobs = max_blobs

    def threshold_for(self, image: np.ndarray) -> int:
        if isinstance(self.threshold, str):
            if self.threshold != "adaptive":
                raise ValueError(f"threshold must be an integer or 'adaptive', got {self.threshold!r}")
            return adaptive_threshold(image)
        return int(self.threshold)

    def detect(self, image: np.ndarray, threshold: int | None = None, offset=(0, 0)) -> Blobs:
        """Blobs in ``image`` (or in a window of it: ``offset`` = (u0, v0) of the window's corner).

        Components touching the image border of ``image`` are kept; callers working on windows
        check ``touches`` themselves (see :class:`BlobTracker`).
        """
        thr = self.threshold_for(image) if threshold is None else int(threshold)
        _, mask = cv2.threshold(image, thr, 255, cv2.THRESH_BINARY)
        pts = cv2.findNonZero(mask)
        if pts is None:
            return Blobs.empty()
        # connectedComponents (labels only) is ~8x faster than ...WithStats; the statistics are
        # accumulated over the (few) foreground pixels instead.
        n, labels = cv2.connectedComponents(mask, connectivity=8, ltype=cv2.CV_32S)
        pts = pts.reshape(-1, 2)
        cols = pts[:, 0].astype(np.intp)
        rows = pts[:, 1].astype(np.intp)
        lab = labels[rows, cols]
        cnt = np.bincount(lab, minlength=n).astype(float)
        cand = np.flatnonzero((cnt >= self.min_area) & (cnt <= self.max_area))
        cand = cand[cand > 0]
        if len(cand) == 0:
            return Blobs.empty()
        val = image[rows, cols].astype(float)
        w = val - thr
        sw = np.bincount(lab, weights=w, minlength=n)
        su = np.bincount(lab, weights=w * cols, minlength=n)
        sv = np.bincount(lab, weights=w * rows, minlength=n)
        gu = np.bincount(lab, weights=cols, minlength=n)
        gv = np.bincount(lab, weights=rows, minlength=n)
        with np.errstate(invalid="ignore", divide="ignore"):
            cu, cv_ = gu / cnt, gv / cnt
        d = np.hypot(cols - cu[lab], rows - cv_[lab])
        rad = np.zeros(n)
        np.maximum.at(rad, lab, d)
        peak = np.zeros(n)
        np.maximum.at(peak, lab, val)
        c = cand
        radius = rad[c] + 0.5
        area = cnt[c]
        round_ = np.minimum(1.0, area / (np.pi * radius ** 2))
        uv = np.stack([su[c] / sw[c] + offset[0], sv[c] / sw[c] + offset[1]], 1)
        ok = (radius >= self.min_radius) & (radius <= self.max_radius) & (round_ >= self.min_roundness)
        blobs = Blobs(uv[ok], area[ok], radius[ok], round_[ok], peak[c][ok])
        if len(blobs) > self.max_blobs:
            blobs = blobs.select(np.argsort(-blobs.area)[: self.max_blobs])
        return blobs


def detect_blobs(image: np.ndarray, threshold="adaptive", **kwargs) -> Blobs:
    """Detect IR blobs in one 8-bit grayscale image (see :class:`BlobDetector` for the parameters)."""
    image = check_image(image)
    return BlobDetector(threshold=threshold, **kwargs).detect(image)


class BlobTracker:
    """Blob detection over a camera's frame sequence with Li et al.'s (2012) dynamic search window.

    Parameters
    ----------
    detector : BlobDetector, optional
    window : int
        Half-size of the square search window around each predicted marker (px).
    expected : int
        Number of markers; while fewer are tracked (one hidden by its LED cone, say) the full frame
        is searched every ``refresh_missing`` frames so a reappearing marker is picked up.
    refresh : int
        Search the full frame at least every ``refresh`` frames (0 = never forced).
    refresh_missing : int
        See ``expected``.
    dynamic : bool
        False = always the full frame.

    Attributes
    ----------
    full_frames_ : int
        How many frames were searched in full.
    frames_ : int
        Frames processed.
    """

    def __init__(self, detector: BlobDetector | None = None, window: int = 56, expected: int = 3,
                 refresh: int = 30, refresh_missing: int = 4, dynamic: bool = True):
        self.detector = detector or BlobDetector()
        self.window = window
        self.expected = expected
        self.refresh = refresh
        self.refresh_missing = refresh_missing
        self.dynamic = dynamic
        self.reset()

    def reset(self):
        self._prev = None          # (N,2) positions in the previous frame
        self._prev2 = None         # matched positions one frame earlier (same order) for motion
        self._since_full = 0
        self.full_frames_ = 0
        self.frames_ = 0
        self._thr = None

    def _predict(self):
        if self._prev is None:
            return None
        if self._prev2 is None:
            return self._prev
        return self._prev + (self._prev - self._prev2)

    def detect(self, image: np.ndarray) -> Blobs:
        """Blobs of the next frame of the sequence."""
        H, W = image.shape
        self.frames_ += 1
        pred = self._predict() if self.dynamic else None
        missing = pred is not None and len(pred) < self.expected
        full = pred is None or len(pred) == 0 or bool(self.refresh and self._since_full >= self.refresh) or \
            bool(missing and self._since_full >= self.refresh_missing)
        if not full:
            thr = self._thr if self._thr is not None else self.detector.threshold_for(image)
            r = self.window
            S = 2 * r + 1
            c = np.round(pred).astype(int)
            n = len(c)
            # all windows stacked into one canvas (zero rows between them): one threshold +
            # connected-components pass instead of one per window
            canvas = np.zeros((n * (S + 1), S), dtype=np.uint8)
            u0 = c[:, 0] - r
            v0 = c[:, 1] - r
            for k in range(n):
                a0, a1 = max(0, u0[k]), min(W, u0[k] + S)
                b0, b1 = max(0, v0[k]), min(H, v0[k] + S)
                if a0 < a1 and b0 < b1:
                    canvas[k * (S + 1) + b0 - v0[k]:k * (S + 1) + b1 - v0[k], a0 - u0[k]:a1 - u0[k]] = image[b0:b1, a0:a1]
            found = self.detector.detect(canvas, thr)
            k = np.clip((found.uv[:, 1] // (S + 1)).astype(int), 0, n - 1)
            lu = found.uv[:, 0]
            lv = found.uv[:, 1] - k * (S + 1)
            # a blob cut by a window edge that is not an image edge is unreliable
            cut = ((lu - found.radius < 0.5) & (u0[k] > 0)) | ((lu + found.radius > S - 1.5) & (u0[k] + S < W)) | \
                  ((lv - found.radius < 0.5) & (v0[k] > 0)) | ((lv + found.radius > S - 1.5) & (v0[k] + S < H))
            lost = bool(cut.any()) or len(np.unique(k[~cut])) < n
            found.uv = np.stack([lu + u0[k], lv + v0[k]], 1)
            parts = [found.select(~cut)]
            blobs = _dedupe(Blobs.concat(parts))
            if lost:
                full = True       # Li et al.: lost in the window → search the whole frame (this frame)
        if full:
            self._thr = self.detector.threshold_for(image)
            blobs = self.detector.detect(image, self._thr)
            self.full_frames_ += 1
            self._since_full = 0
        else:
            self._since_full += 1
        self._update(blobs)
        return blobs

    def _update(self, blobs: Blobs):
        cur = blobs.uv
        if self._prev is not None and len(cur) and len(self._prev):
            d = np.linalg.norm(cur[:, None] - self._prev[None], axis=-1)
            j = np.argmin(d, 1)
            near = d[np.arange(len(cur)), j] < 2 * self.window
            prev2 = np.where(near[:, None], self._prev[j], cur)
        else:
            prev2 = None
        self._prev2 = prev2
        self._prev = cur.copy() if len(cur) else None


def _dedupe(blobs: Blobs, tol: float = 1.0) -> Blobs:
    if len(blobs) < 2:
        return blobs
    d = np.linalg.norm(blobs.uv[:, None] - blobs.uv[None], axis=-1)
    dup = np.triu(d < tol, 1).any(0)
    return blobs.select(~dup)


def detect_recording(rec, tracker_factory=None, progress=None) -> pd.DataFrame:
    """Detect blobs in every raw frame of a recording → markers.csv rows (v1 columns).

    Parameters
    ----------
    rec : Recording
        Read from a folder with ``frames/<camera>/`` for its cameras.
    tracker_factory : callable, optional
        ``camera → BlobTracker``; default one tracker per camera with ``expected`` = marker count.
    progress : callable, optional
        Called as ``progress(done, total)`` frames.

    Returns
    -------
    DataFrame
        ``t, camera, u, v`` ordered by time then camera (rig order); a frame without blobs has one
        row with empty ``u, v``.

    Raises
    ------
    InputError
        No frames, frames of the wrong size or dtype, unreadable images.
    """

    if not rec.frames:
        raise InputError("recording has no raw frames (frames/<camera>/times.csv)", file=rec.path)
    names = [c.name for c in rec.rig.cameras if c.name in rec.frames]
    total = sum(len(rec.frames[n]) for n in names)
    done = 0
    rows = []
    for ci, name in enumerate(names):
        cam = rec.rig.camera(name)
        tracker = tracker_factory(cam) if tracker_factory else BlobTracker(expected=max(1, len(rec.rig.paddle.markers)))
        times = rec.frames[name]
        for index, t in zip(times["index"].to_numpy(), times["t"].to_numpy(dtype=float)):
            image = read_frame(rec, name, int(index))
            check_image(image, cam.width, cam.height, rec.frame_path(name, index))
            b = tracker.detect(image)
            if len(b):
                rows.append(pd.DataFrame({"t": t, "camera": name, "u": b.uv[:, 0], "v": b.uv[:, 1], "_c": ci}))
            else:
                rows.append(pd.DataFrame({"t": [t], "camera": [name], "u": [np.nan], "v": [np.nan], "_c": [ci]}))
            done += 1
            if progress is not None:
                progress(done, total)
    df = pd.concat(rows, ignore_index=True)
    df = df.sort_values(["t", "_c"], kind="stable").drop(columns="_c").reset_index(drop=True)
    return df[["t", "camera", "u", "v"]]
