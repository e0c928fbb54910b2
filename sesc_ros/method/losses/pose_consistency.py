"""Pose consistency across cameras (SESC eq. 3): every camera's ego-motion, expressed in the
reference frame through the extrinsics, must equal the reference camera's ego-motion."""

from __future__ import annotations

import torch
from torch import Tensor

from ..geometry import geodesic_angle, invert_transform, matrix_to_axis_angle


def ego_motion_in_reference(E: Tensor, P: Tensor) -> Tensor:
    """``C_i = E_i^-1 P_i E_i`` for E (..., 4, 4) = ``T_{cam_i <- ref}`` and P = ``T_{cam_i@k <- cam_i@0}``."""
    return invert_transform(E) @ P @ E


def pose_consistency_loss(E: Tensor, P: Tensor, ref_index: int, rot_weight: float = 1.0,
                          trans_weight: float = 1.0) -> tuple[Tensor, dict[str, Tensor]]:
    """E (N, 4, 4) float64 extrinsics, or (B, N, 4, 4) per sample (per-sequence residuals);
    P (B, N, K, 4, 4) per-camera ego-motion for K contexts.

    Returns the loss (sum over non-reference cameras and contexts of batch means) and its parts.
    """
    P = P.double()
    C = ego_motion_in_reference(E[None, :, None] if E.dim() == 3 else E[:, :, None], P)  # (B, N, K, 4, 4)
    C_ref = C[:, ref_index:ref_index + 1]
    others = [i for i in range(E.shape[0]) if i != ref_index]
    C_o = C[:, others]
    rot = geodesic_angle(C_o[..., :3, :3], C_ref[..., :3, :3].expand_as(C_o[..., :3, :3]))  # (B, N-1, K)
    trans = ((C_o[..., :3, 3] - C_ref[..., :3, 3]) ** 2).sum(-1)
    rot_term = rot.mean(0).sum()
    trans_term = trans.mean(0).sum()
    loss = rot_weight * rot_term + trans_weight * trans_term
    return loss, {'pc_rot': rot_term.detach(), 'pc_trans': trans_term.detach()}


def rotation_fit(R_E: Tensor, P: Tensor, ref_index: int) -> tuple[Tensor, Tensor, Tensor]:
    """How well rotations ``R_E`` (N, 3, 3) explain the ego-motion P (B, N, K, 4, 4).

    Returns per camera (N,) the RMS angle [rad] by which its ego-rotation expressed in the
    reference frame (``R_E^T R_P R_E``) misses the reference camera's, the RMS angle [rad] between
    its direction of travel and the reference's rotated into it (``R_E t_ref``; lever arms are
    negligible at one frame's rotation), and () the RMS ego-rotation of the reference: the scale
    the first residual is judged against. A rigid rig explains good ego-motion to a small
    fraction of it; noise cannot be explained at all.
    """
    P = P.double()
    RP, tP = P[..., :3, :3], P[..., :3, 3]
    R = R_E[None, :, None].double()
    C = R.transpose(-1, -2) @ RP @ R                                   # (B, N, K, 3, 3)
    rot_res = geodesic_angle(C, C[:, ref_index:ref_index + 1].expand_as(C)).pow(2).mean((0, 2)).sqrt()
    t_ref = (R @ tP[:, ref_index:ref_index + 1, ..., None])[..., 0]    # (B, N, K, 3)
    cos = torch.nn.functional.cosine_similarity(tP, t_ref, dim=-1, eps=1e-9)
    dir_res = torch.arccos(cos.clamp(-1.0, 1.0)).pow(2).mean((0, 2)).sqrt()
    eye = torch.eye(3, dtype=RP.dtype, device=RP.device).expand_as(RP[:, ref_index])
    magnitude = geodesic_angle(RP[:, ref_index], eye).pow(2).mean().sqrt()
    return rot_res, dir_res, magnitude


def turn_axis(R_ref: Tensor, yaw: Tensor) -> Tensor:
    """The slope (3,) of the reference camera's rotation vectors regressed on the odometry's signed
    yaw through one fixed axis: ``R_ref`` (M, K, 3, 3) predicted rotations ``T_{cam@k <- cam@0}``,
    ``yaw`` (M, K) the signed yaw turned from frame 0 to frame k. Its direction is the camera's
    down axis (a left turn turns ``T_{k <- 0}`` about it), its length how much of the turning the
    rotations follow."""
    r = matrix_to_axis_angle(R_ref.double()).reshape(-1, 3)
    y = yaw.double().to(r.device).reshape(-1)
    return (r * y[:, None]).sum(0) / y.square().sum().clamp_min(1e-12)


def yaw_gain(R_ref: Tensor, yaw: Tensor) -> float:
    """How much of the odometry's turning the reference camera's ego-rotation follows, axis and sign.

    The length of ``turn_axis``: 1 for a net that sees every turn, 0 for one that sees none,
    predicts a constant rotation, or a random axis. Unlike the predicted angle alone, it also
    judges a net whose angle is set from the odometry.
    """
    return float(turn_axis(R_ref, yaw).norm())


# Ridge weight (sigma_motion / sigma_prior)^2: ~2 cm per-frame translation noise of the ego-motion
# against a 0.5 m prior on how far a camera's translation may move from its initial value.
TRANSLATION_PRIOR_WEIGHT = (0.02 / 0.5) ** 2


def eliminate_translation(R_E: Tensor, P: Tensor, ref_index: int, t_init: Tensor,
                          ridge: float = 1e-4, prior_weight: float = TRANSLATION_PRIOR_WEIGHT) -> Tensor:
    """Translations ``t_E`` (N, 3) that minimise the pose-consistency translation term for fixed
    rotations ``R_E`` (N, 3, 3): ``sum |(R_P - I) t_E + t_P - R_E t_ref|^2``, ridge-regularised
    towards ``t_init`` (motion leaves the component along the rotation axis unobservable).
    Differentiable in ``R_E``; the reference row is returned as zeros."""
    P = P.double()
    RP, tP = P[..., :3, :3], P[..., :3, 3]                     # (B, N, K, 3, 3), (B, N, K, 3)
    eye = torch.eye(3, dtype=P.dtype, device=P.device)
    A = RP - eye
    t_ref = tP[:, ref_index:ref_index + 1]                     # (B, 1, K, 3)
    b = (R_E[None, :, None] @ t_ref[..., None])[..., 0] - tP   # (B, N, K, 3)
    AtA = (A.transpose(-1, -2) @ A).sum((0, 2))                # (N, 3, 3)
    Atb = (A.transpose(-1, -2) @ b[..., None])[..., 0].sum((0, 2))
    lam = ridge * AtA.diagonal(dim1=-2, dim2=-1).sum(-1)[:, None, None] / 3.0 + prior_weight
    t = torch.linalg.solve(AtA + lam * eye, Atb + lam[..., 0] * t_init)
    mask = torch.ones(t.shape[0], 1, dtype=t.dtype, device=t.device)
    mask[ref_index] = 0.0
    return t * mask
