"""Batched, differentiable rigid-body and camera geometry (torch).

Conventions (see docs/conventions.md): transforms are 4x4 homogeneous matrices ``T_{a <- b}``
mapping points from frame b into frame a; Euler angles are ``R = Rx(x) @ Ry(y) @ Rz(z)``;
camera frames are optical (x right, y down, z forward).
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

GEODESIC_EPS = 1e-12  # clamp margin inside acos; keep the geodesic finite and differentiable


def _rot_x(a: Tensor) -> Tensor:
    c, s, o, z = torch.cos(a), torch.sin(a), torch.ones_like(a), torch.zeros_like(a)
    return torch.stack([o, z, z, z, c, -s, z, s, c], -1).reshape(*a.shape, 3, 3)


def _rot_y(a: Tensor) -> Tensor:
    c, s, o, z = torch.cos(a), torch.sin(a), torch.ones_like(a), torch.zeros_like(a)
    return torch.stack([c, z, s, z, o, z, -s, z, c], -1).reshape(*a.shape, 3, 3)


def _rot_z(a: Tensor) -> Tensor:
    c, s, o, z = torch.cos(a), torch.sin(a), torch.ones_like(a), torch.zeros_like(a)
    return torch.stack([c, -s, z, s, c, z, z, z, o], -1).reshape(*a.shape, 3, 3)


def euler_to_matrix(euler: Tensor) -> Tensor:
    """(..., 3) Euler angles (x, y, z) -> (..., 3, 3) rotation ``Rx(x) Ry(y) Rz(z)``."""
    return _rot_x(euler[..., 0]) @ _rot_y(euler[..., 1]) @ _rot_z(euler[..., 2])


def matrix_to_euler(R: Tensor) -> Tensor:
    """Inverse of :func:`euler_to_matrix` (y in [-pi/2, pi/2])."""
    y = torch.asin(R[..., 0, 2].clamp(-1.0, 1.0))
    x = torch.atan2(-R[..., 1, 2], R[..., 2, 2])
    z = torch.atan2(-R[..., 0, 1], R[..., 0, 0])
    return torch.stack([x, y, z], -1)


def skew(v: Tensor) -> Tensor:
    """(..., 3) -> (..., 3, 3) the cross-product matrix ``[v]x`` (``[v]x u = v x u``)."""
    zero = torch.zeros_like(v[..., 0])
    return torch.stack([zero, -v[..., 2], v[..., 1], v[..., 2], zero, -v[..., 0],
                        -v[..., 1], v[..., 0], zero], -1).reshape(*v.shape[:-1], 3, 3)


def axis_angle_to_matrix(v: Tensor) -> Tensor:
    """Rodrigues: (..., 3) axis-angle -> (..., 3, 3); exact and smooth at zero angle."""
    theta2 = (v * v).sum(-1, keepdim=True)[..., None]  # (..., 1, 1)
    theta = torch.sqrt(theta2.clamp_min(1e-30))
    small = theta2 < 1e-8
    # sin(t)/t and (1-cos t)/t^2 with Taylor fallbacks near 0
    a = torch.where(small, 1.0 - theta2 / 6.0, torch.sin(theta) / theta)
    b = torch.where(small, 0.5 - theta2 / 24.0, (1.0 - torch.cos(theta)) / theta2.clamp_min(1e-30))
    K = skew(v)
    eye = torch.eye(3, dtype=v.dtype, device=v.device).expand_as(K)
    return eye + a * K + b * (K @ K)


def matrix_to_axis_angle(R: Tensor) -> Tensor:
    """(..., 3, 3) -> (..., 3) axis-angle (angle in [0, pi])."""
    cos = ((R.diagonal(dim1=-2, dim2=-1).sum(-1) - 1.0) / 2.0).clamp(-1.0, 1.0)
    theta = torch.acos(cos)
    w = torch.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0],
                     R[..., 1, 0] - R[..., 0, 1]], -1)
    sin = torch.sin(theta)
    small = sin.abs() < 1e-6
    scale = torch.where(small, 0.5 + theta**2 / 12.0, theta / (2.0 * sin.where(~small, torch.ones_like(sin))))
    out = w * scale[..., None]
    near_pi = small & (theta > 1.0)
    if near_pi.any():  # axis from the symmetric part: R = 2aa^T - I at theta = pi
        S = (R[near_pi] + torch.eye(3, dtype=R.dtype, device=R.device)) / 2.0
        idx = S.diagonal(dim1=-2, dim2=-1).argmax(-1)
        axis = S[torch.arange(S.shape[0]), idx]
        axis = axis / axis.norm(dim=-1, keepdim=True)
        out = out.clone()
        out[near_pi] = axis * theta[near_pi][..., None]
    return out


def make_transform(R: Tensor, t: Tensor) -> Tensor:
    """(..., 3, 3), (..., 3) -> (..., 4, 4)."""
    T = torch.zeros(*R.shape[:-2], 4, 4, dtype=R.dtype, device=R.device)
    T[..., :3, :3] = R
    T[..., :3, 3] = t
    T[..., 3, 3] = 1.0
    return T


def invert_transform(T: Tensor) -> Tensor:
    """Closed-form inverse of rigid (..., 4, 4) transforms."""
    R = T[..., :3, :3]
    Rt = R.transpose(-1, -2)
    return make_transform(Rt, -(Rt @ T[..., :3, 3:4])[..., 0])


def pose_vector_to_transform(axis_angle: Tensor, translation: Tensor) -> Tensor:
    """Pose-net output (axis-angle, translation) -> (..., 4, 4)."""
    return make_transform(axis_angle_to_matrix(axis_angle), translation)


def euler_translation_to_transform(euler: Tensor, translation: Tensor) -> Tensor:
    return make_transform(euler_to_matrix(euler), translation)


def geodesic_angle(R1: Tensor, R2: Tensor) -> Tensor:
    """Angle (rad) of ``R1 R2^T``, computed in float64 with acos clamped away from +-1."""
    R1d, R2d = R1.double(), R2.double()
    cos = ((R1d * R2d).sum((-1, -2)) - 1.0) / 2.0  # tr(R1 R2^T) = sum of elementwise product
    return torch.acos(cos.clamp(-1.0 + GEODESIC_EPS, 1.0 - GEODESIC_EPS))


def rotation_error_deg(R_pred: Tensor, R_gt: Tensor) -> Tensor:
    return geodesic_angle(R_pred, R_gt) * (180.0 / math.pi)


def pixel_grid(height: int, width: int, dtype: torch.dtype = torch.float32,
               device: torch.device | str = 'cpu', row0: int = 0) -> Tensor:
    """(3, H*W) homogeneous pixel centres (u, v, 1) with integer coordinates at pixel centres;
    ``row0``: the grid covers image rows row0 .. row0 + H - 1 (a band of a taller image)."""
    v, u = torch.meshgrid(torch.arange(row0, row0 + height, dtype=dtype, device=device),
                          torch.arange(width, dtype=dtype, device=device), indexing='ij')
    return torch.stack([u.reshape(-1), v.reshape(-1), torch.ones(height * width, dtype=dtype, device=device)])


def to_source_grid(K_target: Tensor, K_source: Tensor, T_source_target: Tensor,
                    source_hw: tuple[int, int]) -> tuple[Tensor, Tensor]:
    """(B, 3, 3) ``A`` and (B, 3, 1) ``b`` such that a target pixel (u, v, 1) at depth d lands at
    ``q = d (A (u, v, 1)) + b`` with ``q[:2] / q[2]`` its ``grid_sample`` coordinates in the source
    (align_corners) and ``q[2]`` its depth in the source camera: the back-projection, the rigid
    motion, the projection and the grid's normalisation composed once per pair, not once per pixel."""
    Hs, Ws = source_hw
    to_grid = T_source_target.new_tensor([[2.0 / (Ws - 1), 0.0, -1.0], [0.0, 2.0 / (Hs - 1), -1.0], [0.0, 0.0, 1.0]])
    P = to_grid @ K_source.to(T_source_target.dtype)[:, :3, :3]
    A = P @ T_source_target[:, :3, :3] @ torch.linalg.inv(K_target.to(T_source_target.dtype)[:, :3, :3])
    return A, P @ T_source_target[:, :3, 3:4]


def _source_points(depth_target: Tensor, K_target: Tensor, K_source: Tensor, T_source_target: Tensor,
                   source_hw: tuple[int, int], row0: int) -> Tensor:
    """(B, 3, H*W) ``q`` of :func:`to_source_grid` for every target pixel (rows from ``row0``)."""
    B, _, H, W = depth_target.shape
    A, b = to_source_grid(K_target, K_source, T_source_target, source_hw)
    pix = pixel_grid(H, W, depth_target.dtype, depth_target.device, row0)
    return (A.to(depth_target.dtype) @ pix) * depth_target.reshape(B, 1, H * W) + b.to(depth_target.dtype)


def _lands_inside(q: Tensor, eps: float) -> Tensor:
    """(B, H*W) bool: the point is in front of the source camera and projects inside its image."""
    z = q[:, 2]
    return (z > eps) & (q[:, 0].abs() <= z) & (q[:, 1].abs() <= z)


def source_visibility(depth_target: Tensor, K_target: Tensor, K_source: Tensor, T_source_target: Tensor,
                      source_hw: tuple[int, int], row0: int = 0, eps: float = 1e-6) -> Tensor:
    """(B, 1, H, W) bool: the target pixels that the source view sees (``warp_grid``'s validity),
    without building the sampling grid."""
    B, _, H, W = depth_target.shape
    q = _source_points(depth_target, K_target, K_source, T_source_target, source_hw, row0)
    return _lands_inside(q, eps).reshape(B, 1, H, W)


def warp_grid(depth_target: Tensor, K_target: Tensor, K_source: Tensor, T_source_target: Tensor,
              source_hw: tuple[int, int], row0: int = 0, with_depth: bool = False,
              eps: float = 1e-6) -> tuple[Tensor, ...]:
    """Where each target pixel lands in the source view: ``grid_sample``'s (B, H, W, 2) grid (2.0,
    outside, where invalid) and the validity mask (B, 1, H, W): the point lies in front of the
    source camera and projects inside its (Hs, Ws) image. ``depth_target`` may be the band of target
    rows from ``row0`` on (a loss that ignores the other rows need not warp them). ``with_depth``:
    also each point's depth in the source camera (B, 1, H, W), for an occlusion test."""
    B, _, H, W = depth_target.shape
    q = _source_points(depth_target, K_target, K_source, T_source_target, source_hw, row0)
    z = q[:, 2:3]
    inside = _lands_inside(q.detach(), eps)
    grid = (q[:, :2] / z.clamp_min(eps)).transpose(1, 2)  # (B, H*W, 2)
    grid = torch.where(inside[..., None], grid, 2.0).reshape(B, H, W, 2)
    valid = inside.reshape(B, 1, H, W).to(depth_target.dtype)
    if with_depth:
        return grid, valid, z.reshape(B, 1, H, W)
    return grid, valid


def warp(source: Tensor, depth_target: Tensor, K_target: Tensor, K_source: Tensor,
         T_source_target: Tensor, row0: int = 0, with_depth: bool = False) -> tuple[Tensor, ...]:
    """Synthesize the target view from ``source`` using target depth and ``T_{source <- target}``.

    Returns the warped image (B, C, H, W) and the validity mask (B, 1, H, W) of ``warp_grid``;
    ``with_depth``: also each point's depth in the source camera (B, 1, H, W).
    """
    grid, valid, *z = warp_grid(depth_target, K_target, K_source, T_source_target, source.shape[-2:], row0,
                                with_depth)
    warped = torch.nn.functional.grid_sample(source, grid.to(source.dtype), mode='bilinear',
                                             padding_mode='zeros', align_corners=True)
    return (warped, valid.to(source.dtype), *z)
