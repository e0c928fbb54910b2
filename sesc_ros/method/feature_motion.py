"""Each camera's own direction of travel between two frames from tracked image corners (OpenCV's
corner detector and Lucas-Kanade tracker), at a rotation given, independent of the networks.

The pose net is trained for the photometric loss, and a camera's small sideways slip in a turn is
the part it gets least right (on the ddad6 drive from no prior its hand-eye lever arms came out at
0.35-0.4 of the truth, docs/benchmarks.md). A geometric estimate from a few hundred tracked corners
has no such bias; its translation is a direction only, which is all the hand-eye solve needs
(hand_eye.py). Conventions as the pose net's: ``P = T_{cam@b <- cam@a}``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from ..sample import Sample

MAX_CORNERS = 400
MIN_INLIERS = 20          # fewer RANSAC inliers than this: no motion for the pair
RANSAC_PX = 0.6           # a track's largest distance from its epipolar line [px] (LK tracks are sub-pixel)
BACKTRACK_PX = 0.5        # a track whose reverse flow misses its start by more is dropped
MIN_PARALLAX_PX = 0.8     # median track length below this: too little motion for a direction
RANSAC_TRIALS = 128


@dataclass(frozen=True)
class PairDirection:
    """One camera's direction of travel from frame a to b: the unit translation in camera a's
    optical frame (``x_b = R x_a + t``), and how many tracks agreed with it."""

    t: np.ndarray   # (3,) unit
    inliers: int


def _gray(img: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(np.ascontiguousarray(img), cv2.COLOR_RGB2GRAY)


def track(img_a: np.ndarray, img_b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Corners of ``img_a`` (H, W, 3 uint8 RGB) and where they went in ``img_b``: (M, 2) each,
    pyramidal Lucas-Kanade with a forward-backward check."""
    a, b = _gray(img_a), _gray(img_b)
    pts = cv2.goodFeaturesToTrack(a, MAX_CORNERS, 0.005, 3, blockSize=5)
    if pts is None or len(pts) < MIN_INLIERS:
        return np.zeros((0, 2)), np.zeros((0, 2))
    lk = {'winSize': (13, 13), 'maxLevel': 2,
          'criteria': (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01)}
    fwd, ok1, _ = cv2.calcOpticalFlowPyrLK(a, b, pts, None, **lk)
    back, ok2, _ = cv2.calcOpticalFlowPyrLK(b, a, fwd, None, **lk)
    good = (ok1[:, 0] == 1) & (ok2[:, 0] == 1) & (np.linalg.norm(back - pts, axis=-1)[:, 0] < BACKTRACK_PX)
    return pts[good, 0].astype(np.float64), fwd[good, 0].astype(np.float64)


def _depth_sign(R: np.ndarray, t: np.ndarray, xa: np.ndarray, xb: np.ndarray) -> float:
    """+1 when most tracks triangulate in front of camera a with translation ``t``, else -1."""
    Rxa = xa @ R.T
    c = np.cross(xb, Rxa)
    lam = -np.einsum('ij,ij->i', np.cross(xb, t[None]), c) / np.maximum(np.einsum('ij,ij->i', c, c), 1e-12)
    return 1.0 if np.sum(lam > 0) >= np.sum(lam < 0) else -1.0


def _epipolar_px(t: np.ndarray, rows: np.ndarray, Rxa: np.ndarray, f: float) -> np.ndarray:
    """Each track's distance from its epipolar line in image b [px]: (..., M) for unit
    directions ``t`` (..., 3), tracks' equations ``rows`` and rotated rays ``Rxa`` (M, 3)."""
    line = np.cross(t[..., None, :], Rxa)
    return np.abs(np.einsum('mj,...j->...m', rows, t)) / np.maximum(np.linalg.norm(line[..., :2], axis=-1), 1e-12) * f


def pair_direction(img_a: np.ndarray, img_b: np.ndarray, K: np.ndarray, R: np.ndarray,
                   rng: np.random.Generator) -> PairDirection | None:
    """The camera's direction of travel from frame a to b, given its rotation ``R`` (from the
    odometry's turn), or None where the tracks do not determine it.

    With the rotation known each track gives one linear equation, ``t . (R x_a x x_b) = 0``, two
    tracks a direction: a two-point RANSAC, refit on its inliers, with the sign that puts the
    tracked points in front of the camera. Far better conditioned on small images than the
    five-point essential matrix, whose rotation trades against the direction."""
    pa, pb = track(img_a, img_b)
    if len(pa) < MIN_INLIERS or np.median(np.linalg.norm(pb - pa, axis=-1)) < MIN_PARALLAX_PX:
        return None
    Kinv = np.linalg.inv(K)
    xa = np.c_[pa, np.ones(len(pa))] @ Kinv.T
    xb = np.c_[pb, np.ones(len(pb))] @ Kinv.T
    Rxa = xa @ R.T
    rows = np.cross(Rxa, xb)
    f = float(K[0, 0])
    pick = rng.integers(0, len(rows), size=(RANSAC_TRIALS, 2))
    cand = np.cross(rows[pick[:, 0]], rows[pick[:, 1]])
    norm = np.linalg.norm(cand, axis=-1)
    cand = cand[norm > 1e-12] / norm[norm > 1e-12, None]
    if not len(cand):
        return None
    inl = _epipolar_px(cand, rows, Rxa, f) < RANSAC_PX              # (T, M)
    best = int(np.argmax(inl.sum(1)))
    mask = inl[best]
    for _ in range(2):  # refit on the inliers: the least-squares null direction of their equations
        if mask.sum() < MIN_INLIERS:
            return None
        r = rows[mask]
        t = np.linalg.eigh(r.T @ r)[1][:, 0]
        mask = _epipolar_px(t, rows, Rxa, f) < RANSAC_PX
    if mask.sum() < MIN_INLIERS:
        return None
    t = t * _depth_sign(R, t, xa[mask], xb[mask])
    return PairDirection(t, int(mask.sum()))


@dataclass(frozen=True)
class FeatureMotions:
    """Every camera's motion from frame t to t-1 and to t+1 over M samples, as arrays (so that
    torchrun ranks can join theirs); a pair without a motion is ``valid`` False."""

    R: np.ndarray      # (M, N, 2, 3, 3)
    t: np.ndarray      # (M, N, 2, 3) unit
    valid: np.ndarray  # (M, N, 2) bool


def sample_motions(samples: Sequence[Sample], rotations: np.ndarray, seed: int = 0) -> FeatureMotions:
    """The feature motions of ``samples`` (their frames t-1, t, t+1 at the training resolution)
    with each camera's rotation over each pair given (M, N, 2, 3, 3), P = T_{cam@k <- cam@t}."""
    rng = np.random.default_rng(seed)
    n = rotations.shape[1]
    t = np.zeros((len(samples), n, 2, 3))
    valid = np.zeros((len(samples), n, 2), dtype=bool)
    for m, s in enumerate(samples):
        for c in range(n):
            for j, k in enumerate((0, 2)):
                pm = pair_direction(s.images[c, 1], s.images[c, k], s.K[c], rotations[m, c, j], rng)
                if pm is not None:
                    t[m, c, j], valid[m, c, j] = pm.t, True
    return FeatureMotions(np.asarray(rotations, dtype=np.float64), t, valid)
