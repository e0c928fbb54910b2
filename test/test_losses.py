"""Loss building blocks behave as defined in METHOD.md."""

import torch
from torch.nn import functional as F

from sesc_ros.losses.photometric import photometric_error, ssim
from sesc_ros.losses.smoothness import smoothness_loss
from sesc_ros.model import scale_translation


def _ssim_with_avg_pool(x, y):
    c1, c2 = 0.01**2, 0.03**2
    x, y = F.pad(x, (1, 1, 1, 1), mode='reflect'), F.pad(y, (1, 1, 1, 1), mode='reflect')
    mx, my = F.avg_pool2d(x, 3, 1), F.avg_pool2d(y, 3, 1)
    sx, sy = F.avg_pool2d(x * x, 3, 1) - mx**2, F.avg_pool2d(y * y, 3, 1) - my**2
    sxy = F.avg_pool2d(x * y, 3, 1) - mx * my
    return ((1 - (2 * mx * my + c1) * (2 * sxy + c2) / ((mx**2 + my**2 + c1) * (sx + sy + c2))) / 2).clamp(0, 1)


def test_ssim_matches_the_textbook_definition():
    g = torch.Generator().manual_seed(0)
    a, b = torch.rand(2, 3, 20, 30, generator=g), torch.rand(2, 3, 20, 30, generator=g)
    assert torch.allclose(ssim(a, b), _ssim_with_avg_pool(a, b), atol=1e-5)
    assert ssim(a, a).abs().max() < 1e-4
    assert photometric_error(a, a).abs().max() < 1e-4
    assert photometric_error(a, b).mean() > 0.2


def test_smoothness_is_zero_for_constant_depth_and_edge_aware():
    img = torch.rand(1, 3, 16, 16)
    assert smoothness_loss(torch.full((1, 1, 16, 16), 5.0), img) == 0
    step = torch.ones(1, 1, 16, 16)
    step[..., 8:] = 2.0
    flat = torch.zeros(1, 3, 16, 16)
    edge = flat.clone()
    edge[..., 8:] = 1.0
    assert smoothness_loss(step, edge) < smoothness_loss(step, flat)


def test_velocity_scaling_sets_length_and_keeps_direction_gradient():
    t = torch.tensor([[0.3, -0.1, 2.0]], requires_grad=True)
    out = scale_translation(t, torch.tensor([0.9]))
    assert torch.allclose(out.norm(dim=-1), torch.tensor([0.9]), atol=1e-6)
    assert torch.allclose(out / 0.9, t / t.norm(), atol=1e-6)
    out[0, 0].backward()
    # |t| is not detached: moving t along itself does not change the output
    assert abs(float(t.grad @ t.detach()[0])) < 1e-6


def test_pooled_intrinsics_follow_the_pixel_centre_convention():
    from sesc_ros.model import _scale_K

    K = torch.tensor([[[100.0, 0.0, 79.5], [0.0, 100.0, 47.5], [0.0, 0.0, 1.0]]])
    p = torch.tensor([0.3, -0.2, 4.0])
    u = (K[0] @ p / p[2])[:2]
    u4 = (_scale_K(K, 4)[0] @ p / p[2])[:2]
    assert torch.allclose(u4, (u - 1.5) / 4)  # pooled pixel j covers original pixels 4j .. 4j + 3
