"""Loss building blocks behave as defined in METHOD.md."""

import numpy as np
import torch
from torch.nn import functional as F

from sesc_ros.method.losses.photometric import photometric_error, ssim
from sesc_ros.method.losses.smoothness import smoothness_loss
from sesc_ros.method.model import scale_translation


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


def test_rotation_from_odometry_sets_every_cameras_angle_where_the_yaw_is_known(tiny_config):
    """The pose net keeps the axis; the angle is the odometry's yaw turned over each interval, for
    every camera; samples without a yaw rate (turn None) keep the net's own angle, as does the switch."""
    from conftest import dummy_sample

    from sesc_ros.method.geometry import matrix_to_axis_angle
    from sesc_ros.method.model import SescModel
    from sesc_ros.method.rig import LearnableRig
    from sesc_ros.sample import collate

    torch.manual_seed(0)
    cams = [{'name': 'a'}, {'name': 'b'}]
    with_turn = dummy_sample(2)
    with_turn.turn = np.array([[0.02, 0.03], [0.025, 0.035]])
    samples = [with_turn, dummy_sample(2, seed=1)]
    angles = {}
    for on in (True, False):
        cfg = tiny_config(cams, {'rotation_from_odometry': on})
        model = SescModel(cfg, LearnableRig(['a', 'b'], 'a')).eval()
        torch.manual_seed(0)
        model.pose_net.load_state_dict(SescModel(cfg, LearnableRig(['a', 'b'], 'a')).pose_net.state_dict())
        with torch.no_grad():
            P = model.predict_poses(collate(samples, torch.device('cpu')))
        angles[on] = matrix_to_axis_angle(P[..., :3, :3].double()).norm(dim=-1)  # (B, N, 2)
    assert torch.allclose(angles[True][0], torch.from_numpy(with_turn.turn), rtol=1e-2)
    assert torch.allclose(angles[True][1], angles[False][1], atol=1e-6)  # no yaw rate: the net's own angle
    assert not torch.allclose(angles[False][0], torch.from_numpy(with_turn.turn), atol=1e-3)


def test_pooled_intrinsics_follow_the_pixel_centre_convention():
    from sesc_ros.method.model import _scale_K

    K = torch.tensor([[[100.0, 0.0, 79.5], [0.0, 100.0, 47.5], [0.0, 0.0, 1.0]]])
    p = torch.tensor([0.3, -0.2, 4.0])
    u = (K[0] @ p / p[2])[:2]
    u4 = (_scale_K(K, 4)[0] @ p / p[2])[:2]
    assert torch.allclose(u4, (u - 1.5) / 4)  # pooled pixel j covers original pixels 4j .. 4j + 3


def test_masked_pixels_do_not_enter_the_photometric_terms(tiny_config, tmp_path):
    """cameras.<n>.mask (e.g. the ego body): changing the target image inside the masked region
    leaves the temporal and spatial losses unchanged; outside it, they change."""
    import cv2
    import numpy as np
    import pytest
    from conftest import dummy_sample

    from sesc_ros.config import ConfigError
    from sesc_ros.method.model import Forward, SescModel
    from sesc_ros.method.rig import LearnableRig
    from sesc_ros.sample import collate

    mask = np.full((128, 128), 255, np.uint8)
    mask[80:, :] = 0  # bottom 3/8 of the image: the car's bonnet
    cv2.imwrite(str(tmp_path / 'front.png'), mask)
    cams = [{'name': 'front', 'neighbors': ['left'], 'mask': str(tmp_path / 'front.png')},
            {'name': 'left', 'neighbors': ['front']}]
    cfg = tiny_config(cams, {'crop_bottom': 0.0})
    model = SescModel(cfg, LearnableRig(['front', 'left'], 'front'))
    sample = dummy_sample(2)
    depth = [torch.full((2, 1, 64, 64), 8.0)]
    poses = torch.eye(4).repeat(1, 2, 2, 1, 1)
    poses[..., 2, 3] = 0.5

    def losses(images):
        s = dummy_sample(2)
        s.images = images
        batch = collate([s], torch.device('cpu'))
        terms = model.losses(batch, Forward(depth, poses), frozenset({'temporal', 'spatial'}))
        return terms['temporal'].item(), terms['spatial'].item()

    base = losses(sample.images)
    inside, outside = sample.images.copy(), sample.images.copy()
    inside[0, 1, 44:, :] = 255 - inside[0, 1, 44:, :]    # well inside the masked rows (40+ at 64 px)
    outside[0, 1, 8:20, :] = 255 - outside[0, 1, 8:20, :]
    assert losses(inside) == pytest.approx(base, rel=1e-6)
    assert losses(outside)[0] != pytest.approx(base[0], rel=1e-3)
    assert losses(outside)[1] != pytest.approx(base[1], rel=1e-3)
    cams[0]['mask'] = str(tmp_path / 'missing.png')
    with pytest.raises(ConfigError, match='cameras.front.mask'):
        SescModel(tiny_config(cams), LearnableRig(['front', 'left'], 'front'))
