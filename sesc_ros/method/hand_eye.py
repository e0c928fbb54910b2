"""Where each camera sits relative to the reference, from how it moves as the vehicle turns
(hand-eye calibration, the translation half): the start of a translation no prior gives.

For a rigid rig with ``X = T_{cam <- ref}`` each camera's motion is ``P_c = X P_ref X^-1``, whose
translation reads ``t_c = (I - R_c) t_X + R_X t_ref``. A turn shows the lever arm ``t_X`` through
``(I - R_c)``; straight driving shows only the rotation ``R_X``. The camera's own translation is a
direction (feature_motion.py): its length is unknown, so each pair gives the two equations across
it, ``[u_c]x ((I - R_c) t_X + R_X t_ref) = 0``, with ``t_ref`` the reference's direction times the
distance the reference travelled. A small correction ``w`` of stage 2's rotation
(``R_X <- exp([w]x) R_X``) is solved jointly, since a degree of it looks like a lever arm of a
metre over a slight turn. Along the turning axis (the height, for a car on a plane) nothing is
observed, and a sideways offset shows only in how far the camera travels, which a direction does
not say (second order in the turn): every direction the data leave undetermined stays at the start,
for the photometric stages to find. Measured on the ddad6 drive: docs/benchmarks.md.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import torch

from ..sample import Sample
from ..transforms import rotation_matrix
from .feature_motion import FeatureMotions, sample_motions
from .rotation_stage import signed_yaw

PRIOR_SIGMA_M = 2.0       # the start's translation, 1 sigma per axis: a camera somewhere on a vehicle
UNDETERMINED_M = 0.5      # a direction the data determine less well than this stays at the start
HOLD_SIGMA_M = 1e-3       # ... held there this firmly
PRIOR_SIGMA_DEG = 5.0     # stage 2's rotation, 1 sigma per axis, for the joint correction
MIN_PAIRS = 20            # fewer frame pairs with both motions: the camera is not solved
HUBER_K = 1.5             # robust weights: residuals beyond this many robust sigmas count linearly
IRLS_ITERATIONS = 6
MAX_SAMPLES = 200         # samples tracked for the fit (about 0.1 s each for six cameras at 160x96)


def _skew(v: np.ndarray) -> np.ndarray:
    """(..., 3) -> (..., 3, 3) cross-product matrices."""
    z = np.zeros(v.shape[:-1])
    return np.stack([np.stack([z, -v[..., 2], v[..., 1]], -1),
                     np.stack([v[..., 2], z, -v[..., 0]], -1),
                     np.stack([-v[..., 1], v[..., 0], z], -1)], -2)


@dataclass(frozen=True)
class HandEyeFit:
    """One camera's hand-eye solution: t of T_cam<-ref, the rotation correction, and their
    1-sigma (the centre's, in the reference frame: x right, y down, z forward)."""

    translation: np.ndarray        # (3,) t of T_{cam <- ref}
    rotation_correction: np.ndarray  # (3,) axis-angle w: R_X <- exp([w]x) R_X
    centre_std_m: np.ndarray       # (3,) the centre's 1-sigma per reference axis, prior included
    held: np.ndarray               # (3, K) directions (reference frame) the turns left open: kept at the start
    pairs: int                     # frame pairs used
    residual_rms: float            # of the cross-direction residual [m], after robust weighting

    def centre(self, R_X: np.ndarray) -> np.ndarray:
        """The camera's centre (3,) in the reference frame, for the rotation ``R_X`` it was fitted at."""
        return -(rotation_matrix(self.rotation_correction) @ R_X).T @ self.translation


def _rows(R_X: np.ndarray, R_c: np.ndarray, u_c: np.ndarray, t_ref: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Linear rows (P, 3, 6) / (P, 3) in (t_X, w) from P matched pairs: the camera's rotation
    R_c (P, 3, 3) and direction u_c (P, 3), the reference's metric translation t_ref (P, 3)."""
    a = (R_X @ t_ref[..., None])[..., 0]                  # R_X t_ref
    U = _skew(u_c)
    A = np.concatenate([U @ (np.eye(3) - R_c), -U @ _skew(a)], axis=-1)
    b = -(U @ a[..., None])[..., 0]
    return A, b


def solve_camera(R_X: np.ndarray, t_start: np.ndarray, R_c: np.ndarray, u_c: np.ndarray,
                 t_ref: np.ndarray) -> HandEyeFit | None:
    """t of T_cam<-ref from matched frame pairs (_rows), around the start ``t_start``."""
    if len(R_c) < MIN_PAIRS:
        return None
    A, b = _rows(R_X, R_c, u_c, t_ref)
    mean = np.concatenate([t_start, np.zeros(3)])  # the start, and no rotation correction
    x = mean
    for _ in range(IRLS_ITERATIONS):
        r = (A @ x[:, None])[..., 0] - b
        norms = np.linalg.norm(r, axis=-1)
        scale = 1.4826 * float(np.median(norms)) + 1e-12
        w = np.minimum(1.0, HUBER_K * scale / np.maximum(norms, 1e-12))
        sigma2 = max(float(np.sum(w * norms ** 2) / (2 * w.sum())), 1e-12)  # per equation (2 per pair)
        H_data = np.einsum('p,pij,pik->jk', w, A, A) / sigma2
        prior, held = _prior(H_data)
        H = H_data + prior
        g = np.einsum('p,pij,pi->j', w, A, b) / sigma2 + prior @ mean
        x = np.linalg.solve(H, g)
    r = (A @ x[:, None])[..., 0] - b
    norms = np.linalg.norm(r, axis=-1)
    cov = np.linalg.inv(H_data + _prior(H_data, hold_sigma_m=PRIOR_SIGMA_M)[0])
    R_new = rotation_matrix(x[3:]) @ R_X
    centre_cov = R_new.T @ cov[:3, :3] @ R_new
    return HandEyeFit(x[:3], x[3:], np.sqrt(np.clip(np.diag(centre_cov), 0, None)),
                      R_new.T @ held, len(A), float(np.sqrt(np.sum(w * norms ** 2) / w.sum() / 2)))


def _prior(H_data: np.ndarray, hold_sigma_m: float = HOLD_SIGMA_M) -> tuple[np.ndarray, np.ndarray]:
    """The (6, 6) prior information for the data's (6, 6) information: the rotation correction's
    Gaussian, the start's weak one on the translation, and ``hold_sigma_m`` along each
    translation direction the data leave with a standard deviation above UNDETERMINED_M (with the
    rotation correction marginalised); also those directions, (3, K) in the camera frame."""
    rot = np.eye(3) * np.radians(PRIOR_SIGMA_DEG) ** -2
    S = H_data[:3, :3] - H_data[:3, 3:] @ np.linalg.solve(H_data[3:, 3:] + rot, H_data[3:, :3])
    vals, vecs = np.linalg.eigh(0.5 * (S + S.T))
    held = vecs[:, vals < UNDETERMINED_M ** -2]
    prior = np.zeros((6, 6))
    prior[:3, :3] = np.eye(3) * PRIOR_SIGMA_M ** -2 + held @ held.T * hold_sigma_m ** -2
    prior[3:, 3:] = rot
    return prior, held


def solve_rig(R_X: np.ndarray, t_start: np.ndarray, motions: FeatureMotions, ref_dist: np.ndarray,
              ref_index: int, cameras: list[int]) -> dict[int, HandEyeFit]:
    """Per camera index in ``cameras``: its fit from every sample's feature motions and the
    distances the reference travelled over the same pairs (ref_dist (M, 2), metres).
    R_X / t_start: (N, 3, 3) / (N, 3) of T_cam<-ref now."""
    out: dict[int, HandEyeFit] = {}
    ok_ref = motions.valid[:, ref_index] & (ref_dist > 0)
    t_ref = motions.t[:, ref_index] * ref_dist[..., None]
    for c in cameras:
        ok = ok_ref & motions.valid[:, c]
        fit = solve_camera(R_X[c], t_start[c], motions.R[:, c][ok], motions.t[:, c][ok], t_ref[ok])
        if fit is not None:
            out[c] = fit
    return out


def pair_rotations(R_X: np.ndarray, axis: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """Each camera's rotation over each pair (M, N, 2, 3, 3) for a rigid rig turning about the
    reference camera's ``axis`` (its turn axis, stage 2's) by the odometry's signed ``yaw`` (M, 2):
    ``R_c = R_X exp(yaw axis) R_X^T``."""
    R_ref = np.array([[rotation_matrix(axis * y) for y in ys] for ys in yaw]).reshape(*yaw.shape, 3, 3)
    return np.einsum('nij,mkjl,nol->mnkio', R_X, R_ref, R_X)


def fit_from_samples(samples: Sequence[Sample], R_X: np.ndarray, t_start: np.ndarray, axis: np.ndarray,
                     ref_index: int, cameras: list[int], max_samples: int = MAX_SAMPLES,
                     gather: Callable[[torch.Tensor], torch.Tensor] | None = None) -> dict[int, HandEyeFit]:
    """The hand-eye fit of ``cameras`` from up to ``max_samples`` evenly spread samples: their
    tracked corners' directions at the rotations the odometry's yaw gives (feature_motion.py).
    ``gather`` joins the rows of every torchrun rank, so that each solves the same equations
    (every rank calls it, one without samples too)."""
    idx = np.unique(np.linspace(0, len(samples) - 1, min(max_samples, len(samples))).round().astype(int))
    chosen = [samples[int(i)] for i in idx if abs(samples[int(i)].speed) > 0]
    yaw = np.array([signed_yaw(s, ref_index) for s in chosen]).reshape(-1, 2)
    motions = sample_motions(chosen, pair_rotations(R_X, axis / max(np.linalg.norm(axis), 1e-12), yaw))
    dist = np.array([s.dist[ref_index] for s in chosen], dtype=np.float64).reshape(-1, 2)
    if gather is not None:
        R, t, ok, dist = (gather(torch.from_numpy(np.ascontiguousarray(a, dtype=np.float64))).cpu().numpy()
                          for a in (motions.R, motions.t, motions.valid, dist))
        motions = FeatureMotions(R, t, ok > 0.5)
    return solve_rig(R_X, t_start, motions, dist, ref_index, cameras)
