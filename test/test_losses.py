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


def test_the_fused_photometric_error_is_the_definition_and_its_gradient():
    """photometric_error's hand-written backward (one node) against autograd through the definition:
    values and gradients to float rounding, with flat and anticorrelated patches. (SSIM lies in
    [-1, 1], so the clamp to [0, 1] and the L1's kink at equal pixels are not reached here.)"""
    from sesc_ros.method.losses.photometric import _PhotometricError, photometric_error_reference, target_stats

    g = torch.Generator().manual_seed(3)
    x = torch.rand(3, 3, 11, 13, generator=g, dtype=torch.float64)
    x[0, :, :4] = 0.5  # flat patches: sigma_x = 0
    y = torch.rand(3, 3, 11, 13, generator=g, dtype=torch.float64)
    y[1] = 1.0 - x[1]  # anticorrelated: SSIM near -1, the error near its top
    t = target_stats(y)
    x.requires_grad_(True)
    fused = photometric_error(x, t)
    reference = photometric_error_reference(x, t)
    assert torch.allclose(fused, reference, atol=1e-12)
    w = torch.rand(fused.shape, generator=g, dtype=torch.float64)
    (g_fused,) = torch.autograd.grad((fused * w).sum(), x)
    (g_ref,) = torch.autograd.grad((reference * w).sum(), x)
    assert torch.allclose(g_fused, g_ref, atol=1e-10)
    small = target_stats(torch.rand(2, 3, 6, 7, generator=g, dtype=torch.float64))
    assert torch.autograd.gradcheck(lambda v: _PhotometricError.apply(v, small.image, small.mean, small.mean_sq),
                                    (torch.rand(2, 3, 6, 7, generator=g, dtype=torch.float64).requires_grad_(True),))
    # a target with a gradient of its own takes the definition's path, and gets its gradient
    y.requires_grad_(True)
    (g_y,) = torch.autograd.grad(photometric_error(x, y).sum(), y)
    assert g_y.abs().sum() > 0


def test_the_compiled_photometric_kernel_is_the_definition_on_whole_images_shared_targets_and_bands():
    """The C kernel (float32 on the CPU) against the definition in float64, for each way the losses call
    it: a target per prediction, one target row shared by several predictions, and a band of a wider
    target's columns; the smallest images (2 x 2, where the reflection folds both ways) included. The
    torch path (kernel off) gives the same. On a machine with a C compiler the kernel must build."""
    import shutil

    from sesc_ros.method import kernels
    from sesc_ros.method.kernels import photometric as photometric_kernel
    from sesc_ros.method.losses.photometric import photometric_error_reference, select_target, target_stats

    if any(shutil.which(c) for c in ('cc', 'gcc', 'clang')):
        assert photometric_kernel.library() is not None, 'a C compiler is here but the kernel did not build'
    g = torch.Generator().manual_seed(5)
    cases = [(4, 4, 7, 9, 9, False), (2, 5, 2, 2, 2, True), (3, 6, 5, 12, 6, True), (2, 3, 9, 16, 16, True),
             (1, 2, 3, 40, 17, True)]
    try:
        for targets, count, H, W_target, W, shared in cases:
            image = torch.rand(targets, 3, H, W_target, generator=g)
            image[0, :, :2] = 0.5  # a flat patch: sigma = 0
            stats = target_stats(image)
            rows = torch.randint(0, targets, (count,), generator=g) if shared else None
            col0 = torch.randint(0, W_target - W + 1, (count,), generator=g) if W_target > W else None
            if rows is None:
                image = image[:count]
                stats = target_stats(image)
            chosen = select_target(stats, rows, col0, W) if rows is not None else stats
            x = (chosen.image + 0.2 * torch.randn(chosen.image.shape, generator=g)).clamp(0, 1)
            x[-1] = 1.0 - chosen.image[-1]  # anticorrelated: SSIM near -1
            w = torch.rand(count, 1, H, W, generator=g)
            reference_stats = target_stats(image.double())
            reference_target = select_target(reference_stats, rows, col0, W) if rows is not None else reference_stats
            xd = x.double().requires_grad_(True)
            ref = photometric_error_reference(xd, reference_target)
            (g_ref,) = torch.autograd.grad((ref * w.double()).sum(), xd)
            for enabled in (True, False):
                kernels.set_enabled(enabled)
                xf = x.clone().requires_grad_(True)
                err = photometric_error(xf, stats, rows, col0)
                (g_x,) = torch.autograd.grad((err * w).sum(), xf)
                assert err.shape == (count, 1, H, W)
                assert torch.allclose(err.double(), ref, atol=2e-6), (targets, count, H, W, enabled)
                assert torch.allclose(g_x.double(), g_ref, atol=2e-5 * g_ref.abs().max().item()), (H, W, enabled)
    finally:
        kernels.set_enabled(True)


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


def _spatial_reference(model, imgs, K, E, depth, mask, c, level, tc, out, frames):
    """Camera c's spatial term at one level, one neighbour and source time at a time."""
    from torch.nn import functional as F

    from sesc_ros.method.geometry import invert_transform, warp
    from sesc_ros.method.losses.photometric import photometric_error
    from sesc_ros.method.losses.view_synthesis import INVALID
    from sesc_ros.method.model import _scale_K

    B = imgs.shape[0]
    f = 2**level

    def down(x):
        return x if f == 1 else F.avg_pool2d(x, f)

    def warp_m(src, d, Kt, Ks, T, m):
        if m is None:
            return warp(src, d, Kt, Ks, T)
        w, v = warp(torch.cat([src, m], 1), d, Kt, Ks, T)
        return w[:, :-1], v * (w[:, -1:] > 0.999).float()

    def masked_mean(best, keep, m):
        keep = keep * (m if m is not None else 1.0)
        return (best * keep).sum() / keep.sum().clamp_min(1.0)

    target = imgs[:, c, 1]
    errs = []
    for n in model.neighbors[c]:
        E_st = (E[n] @ invert_transform(E[c])).float()
        for k in frames:
            P = torch.eye(4).expand(B, 4, 4) if k == 0 else out.poses[:, n, 0 if k < 0 else 1]
            m_s = None if mask[n] is None else (down(mask[n]) > 0.5).float()
            w, v = warp_m(down(imgs[:, n, 1 + k]), down(depth[:, c]), _scale_K(K[:, c], f),
                          _scale_K(K[:, n], f), P @ E_st, m_s)
            err = photometric_error(w, down(target))
            errs.append(torch.where(v > 0, err, torch.full_like(err, INVALID)))
    best, _ = torch.cat(errs, 1).min(1, keepdim=True)
    h = best.shape[-2]
    rows = torch.zeros_like(best)
    rows[..., int(tc.crop_top * h):h - int(tc.crop_bottom * h), :] = 1.0
    m_t = None if mask[c] is None else (down(mask[c]) > 0.5).float()
    return masked_mean(best, (best < INVALID).float() * rows, m_t)


def _per_camera_reference(model, batch, out, tc, frames=(0, -1, 1)):
    """The rig's temporal and spatial terms computed one camera and one source view at a time
    (the definition in METHOD.md; the model batches them); ``frames``: the spatial term's source times."""
    from torch.nn import functional as F

    from sesc_ros.method.geometry import warp
    from sesc_ros.method.losses.photometric import photometric_error
    from sesc_ros.method.losses.view_synthesis import INVALID

    imgs, K = batch.images, batch.K
    B, N, _, _, H, W = imgs.shape
    E = model.rig.stacked()

    def masked_mean(best, keep, mask):
        keep = keep * (mask if mask is not None else 1.0)
        return (best * keep).sum() / keep.sum().clamp_min(1.0)

    def warp_m(src, d, Kt, Ks, T, m):
        if m is None:
            return warp(src, d, Kt, Ks, T)
        w, v = warp(torch.cat([src, m], 1), d, Kt, Ks, T)
        return w[:, :-1], v * (w[:, -1:] > 0.999).float()

    mask = [model.masks[c].expand(B, 1, H, W) if model.use_masks else None for c in range(N)]
    temporal = spatial = 0.0
    for s, d in enumerate(out.depth):
        if out.poses is None:  # same-time spatial pairs only (at the finest depth scale, as below)
            if s:
                continue
            depth = d.reshape(B, N, 1, H, W)
            for c in range(N):
                if not model.neighbors[c]:
                    continue
                for level in range(tc.spatial_levels):
                    spatial = spatial + _spatial_reference(model, imgs, K, E, depth, mask, c, level, tc, out, frames)
            continue
        depth = (d if s == 0 else F.interpolate(d, (H, W), mode='bilinear', align_corners=False)).reshape(B, N, 1, H, W)
        for c in range(N):
            target = imgs[:, c, 1]
            reproj, ident = [], []
            for k, ctx in ((0, imgs[:, c, 0]), (1, imgs[:, c, 2])):
                w, v = warp_m(ctx, depth[:, c], K[:, c], K[:, c], out.poses[:, c, k], mask[c])
                err = photometric_error(w, target)
                reproj.append(torch.where(v > 0, err, torch.full_like(err, INVALID)))
                ident.append(photometric_error(ctx, target))
            ident = torch.cat(ident, 1)
            ident = ident + torch.randn_like(ident) * 1e-5
            best, _ = torch.cat([ident, *reproj], 1).min(1, keepdim=True)
            temporal = temporal + masked_mean(best, (best < INVALID).float(), mask[c])
            if s or not model.neighbors[c]:
                continue
            for level in range(tc.spatial_levels):
                spatial = spatial + _spatial_reference(model, imgs, K, E, depth, mask, c, level, tc, out, frames)
    return temporal / len(out.depth), tc.spatial_weight * spatial / tc.spatial_levels


def test_batched_rig_losses_equal_the_per_camera_definition(tiny_config, tmp_path):
    """Every camera and source view in one batch (speed) computes the same terms as one warp per
    camera and view: uneven neighbour lists, masks, two samples, two depth scales, two spatial levels."""
    import cv2
    import pytest
    from conftest import dummy_sample

    from sesc_ros.method.model import Forward, SescModel
    from sesc_ros.method.rig import LearnableRig
    from sesc_ros.sample import collate

    mask = np.full((64, 64), 255, np.uint8)
    mask[48:, :] = 0
    cv2.imwrite(str(tmp_path / 'm.png'), mask)
    cams = [{'name': 'a', 'neighbors': ['b', 'c']}, {'name': 'b', 'neighbors': ['a'], 'mask': str(tmp_path / 'm.png')},
            {'name': 'c', 'neighbors': []}, {'name': 'd', 'neighbors': ['c']}]
    cfg = tiny_config(cams, {'spatial_levels': 2, 'crop_bottom': 0.0})  # the mask's rows stay in
    prior = {n: np.eye(4) for n in 'abcd'}
    for i, n in enumerate('bcd'):
        prior[n][:3, 3] = [0.3 * (i + 1), 0.05, -0.1 * i]
    model = SescModel(cfg, LearnableRig(list('abcd'), 'a', prior=prior))
    batch = collate([dummy_sample(4, seed=1), dummy_sample(4, seed=2)], torch.device('cpu'))
    gen = torch.Generator().manual_seed(3)
    depth = [4.0 + 8.0 * torch.rand(8, 1, 64, 64, generator=gen), 4.0 + 8.0 * torch.rand(8, 1, 32, 32, generator=gen)]
    poses = torch.eye(4).repeat(2, 4, 2, 1, 1)
    poses[..., 2, 3] = torch.tensor([-0.4, 0.4])
    poses[..., 0, 3] = 0.05 * torch.randn(2, 4, 2, generator=gen)
    out = Forward(depth, poses)
    torch.manual_seed(0)
    terms = model.losses(batch, out, frozenset({'temporal', 'spatial'}))
    torch.manual_seed(0)
    temporal, spatial = _per_camera_reference(model, batch, out, cfg.train)
    assert terms['temporal'].item() == pytest.approx(temporal.item(), rel=1e-6)
    assert terms['spatial'].item() == pytest.approx(spatial.item(), rel=1e-6)
    assert spatial.item() > 0
    # a stage's temporal_scales keeps the temporal term to the finest scales (here: the full-resolution one)
    torch.manual_seed(0)
    fine = model.losses(batch, out, frozenset({'temporal'}), temporal_scales=1)['temporal'].item()
    torch.manual_seed(0)
    temporal_0, _ = _per_camera_reference(model, batch, Forward(depth[:1], poses), cfg.train)
    assert fine == pytest.approx(temporal_0.item(), rel=1e-6) and fine != pytest.approx(temporal.item(), rel=1e-4)
    # spatial_frames 1 (the polish): same-time pairs alone, without the pose net's ego-motion
    terms_t = model.losses(batch, Forward(depth, None), frozenset({'spatial'}), spatial_frames=1)
    same_time = terms_t['spatial'].item()
    _, spatial_t = _per_camera_reference(model, batch, Forward(depth, None), cfg.train, frames=(0,))
    assert same_time == pytest.approx(spatial_t.item(), rel=1e-6)
    assert same_time != pytest.approx(spatial.item(), rel=1e-3)
    # the identity reprojection computed once per sample (the trainer's cache) is the term's own
    identity = SescModel.identity_errors(batch.images)
    assert identity.shape == (2, 4, 2, 1, 64, 64)
    torch.manual_seed(0)
    cached = model.losses(batch, Forward(depth, poses, identity), frozenset({'temporal'}))['temporal'].item()
    assert cached == terms['temporal'].item()
    # a crop (the reference release's bottom quarter, for a vehicle body in view) leaves the same rows out
    from dataclasses import replace
    cropped = replace(cfg.train, crop_bottom=0.25)
    model.cfg = replace(cfg, train=cropped)
    spatial_c = model.losses(batch, out, frozenset({'spatial'}))['spatial'].item()
    _, reference_c = _per_camera_reference(model, batch, out, cropped)
    assert spatial_c == pytest.approx(reference_c.item(), rel=1e-6)
    assert spatial_c != pytest.approx(spatial.item(), rel=1e-3)


def test_the_hand_written_box_filter_backward_is_the_exact_adjoint():
    from sesc_ros.method.losses.photometric import _box3, _box3_padded

    x = torch.rand(2, 3, 7, 9, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(_box3_padded, (x,))
    assert torch.equal(_box3_padded(x), _box3(F.pad(x, (1, 1, 1, 1), mode='reflect')))


def test_the_photometric_errors_padded_buffers_hold_the_bits_of_pad_of_cat():
    """The fused error writes its box filters' inputs into padded buffers in place of
    ``F.pad(torch.cat(parts))``: the same bits, so the loss and gradient are those of the plain composition."""
    from sesc_ros.method.losses.photometric import _padded_buffer, _reflect_border_, _zero_border_

    parts = [torch.rand(2, 3, 6, 9) for _ in range(3)]
    for pad, fill, mode in ((1, _reflect_border_, 'reflect'), (2, lambda b: _zero_border_(b, 2), 'constant')):
        buf, inner = _padded_buffer(parts[0], 9, pad)
        buf.fill_(float('nan'))  # nothing of the unfilled buffer may survive
        for i, part in enumerate(parts):
            inner[:, 3 * i:3 * i + 3] = part
        assert torch.equal(fill(buf), F.pad(torch.cat(parts, 1), (pad,) * 4, mode=mode))


def test_the_spatial_term_at_twice_the_resolution_is_the_same_term_on_resized_inputs(tiny_config):
    """resolution 2 (the polish above the training resolution): the samples' frames at 2x, the
    frozen depth resized to it, K scaled and the ego-motion as it is, exactly as a 2x model computes it."""
    import pytest
    from conftest import dummy_sample

    from sesc_ros.method.errors import MethodError
    from sesc_ros.method.model import Forward, SescModel, _scale_K
    from sesc_ros.method.rig import LearnableRig
    from sesc_ros.sample import Batch, collate

    cams = [{'name': 'a', 'neighbors': ['b']}, {'name': 'b', 'neighbors': ['a', 'c']},
            {'name': 'c', 'neighbors': ['b']}]
    prior = {n: np.eye(4) for n in 'abc'}
    prior['b'][:3, 3], prior['c'][:3, 3] = [-0.4, 0.02, 0.0], [-0.8, 0.0, 0.05]
    samples = [dummy_sample(3, seed=s) for s in (1, 2)]
    for i, s in enumerate(samples):
        s.hires = np.random.default_rng(10 + i).integers(0, 255, (3, 3, 128, 128, 3), dtype=np.uint8)
    model = SescModel(tiny_config(cams), LearnableRig(list('abc'), 'a', prior=prior))
    batch = collate(samples, torch.device('cpu'), with_hires=True)
    assert batch.hires.shape == (2, 3, 3, 3, 128, 128) and collate(samples, torch.device('cpu')).hires is None
    depth = 4.0 + 8.0 * torch.rand(6, 1, 64, 64, generator=torch.Generator().manual_seed(3))
    poses = torch.eye(4).repeat(2, 3, 2, 1, 1)
    poses[..., 2, 3] = torch.tensor([-0.4, 0.4])
    big = SescModel(tiny_config(cams, model={'height': 128, 'width': 128}), LearnableRig(list('abc'), 'a', prior=prior))
    batch2 = Batch(batch.hires, _scale_K(batch.K, 0.5), batch.dist, batch.speed, batch.yaw_rate, batch.sequence)
    depth2 = F.interpolate(depth, (128, 128), mode='bilinear', align_corners=False)
    for frames, p in ((1, None), (0, poses)):
        got = model.losses(batch, Forward([depth], p), frozenset({'spatial'}), spatial_frames=frames, resolution=2)
        want = big.losses(batch2, Forward([depth2], p), frozenset({'spatial'}), spatial_frames=frames)
        assert got['spatial'].item() == pytest.approx(want['spatial'].item(), rel=1e-6)
        low = model.losses(batch, Forward([depth], p), frozenset({'spatial'}), spatial_frames=frames)
        assert low['spatial'].item() != pytest.approx(got['spatial'].item(), rel=1e-5)  # not the 1x term
    # samples ingested without the second resolution: a clear error, not a silent 1x term
    with pytest.raises(MethodError, match='ingested'):
        model.losses(collate(samples, torch.device('cpu')), Forward([depth], None), frozenset({'spatial'}),
                     spatial_frames=1, resolution=2)


def _yawed(deg: float, x: float) -> torch.Tensor:
    a = np.radians(deg)
    T = torch.eye(4, dtype=torch.float64)
    T[0, 0], T[0, 2], T[2, 0], T[2, 2] = np.cos(a), np.sin(a), -np.sin(a), np.cos(a)
    T[0, 3] = x
    return T


def test_the_spatial_term_over_the_overlap_columns_is_the_term_over_every_column(monkeypatch):
    """A neighbour 50-60 deg away sees a band at the target's edge, a narrow-angle one a band in its
    middle: warping and comparing only those columns (plus SSIM's window) gives the same loss and
    the same gradients as the whole width."""
    import pytest

    from sesc_ros.method.losses import view_synthesis
    from sesc_ros.method.losses.view_synthesis import overlap_columns, spatial_loss

    gen = torch.Generator().manual_seed(5)
    B, H, W = 2, 40, 96
    K = torch.tensor([[60.0, 0, 47.5], [0, 60.0, 19.5], [0, 0, 1]])
    K_tele = torch.tensor([[300.0, 0, 47.5], [0, 300.0, 19.5], [0, 0, 1]])  # sees the middle fifth
    # target camera 0: a left and a right neighbour at t and t+1, and a narrow-angle camera at t
    yaws, shifts = [55.0, -50.0, 55.0, -50.0, 0.0], [-0.4, 0.4, -0.35, 0.45, 0.1]
    P = len(yaws)
    T = torch.stack([_yawed(y, x) for y, x in zip(yaws, shifts, strict=True)]).float()
    transforms = T.repeat_interleave(B, 0).requires_grad_()
    target = torch.rand(B, 3, H, W, generator=gen)
    sources = torch.rand(P * B, 3, H, W, generator=gen)
    depth = (3.0 + 6.0 * torch.rand(P * B, 1, H, W, generator=gen)).requires_grad_()
    K_t = K.expand(P * B, 3, 3)
    K_s = torch.stack([K] * 4 + [K_tele]).repeat_interleave(B, 0)
    masks = (torch.rand(P * B, 1, H, W, generator=gen) > 0.1).float()
    slots = torch.arange(P)
    cols = overlap_columns(depth.detach(), K_t, K_s, transforms.detach(), (H, W))
    assert cols is not None and cols.shape[1] <= W // 2  # the band path runs
    assert cols[-1, 0] > 0 and cols[-1, -1] < W - 1  # the narrow-angle pair's band lies inside the image

    def term():
        loss = spatial_loss(target, sources, depth, K_t, K_s, transforms, slots, P, source_masks=masks)
        grads = torch.autograd.grad(loss, (transforms, depth))
        return loss, grads

    band_loss, (band_dT, band_dD) = term()
    monkeypatch.setattr(view_synthesis, 'BAND_MAX_SHARE', 0.0)  # every band is "most of the image"
    full_loss, (full_dT, full_dD) = term()
    assert band_loss.item() == pytest.approx(full_loss.item(), rel=1e-6)
    assert full_loss.item() > 0.05
    assert torch.allclose(band_dT, full_dT, rtol=1e-4, atol=1e-5 * full_dT.abs().max().item())
    assert torch.allclose(band_dD, full_dD, rtol=1e-4, atol=1e-5 * full_dD.abs().max().item())
    assert full_dT.abs().max() > 0


def test_the_spatial_term_leaves_out_what_the_source_view_sees_occluded():
    """With the neighbour's own depth, a target pixel whose point lies behind something nearer in
    the neighbour's view is left out (the neighbour cannot show it); with no depth known for the
    source (UNSEEN_DEPTH) the term is the plain one."""
    from sesc_ros.method.geometry import warp_grid
    from sesc_ros.method.losses.view_synthesis import _warp_masked, spatial_loss
    from sesc_ros.method.model import UNSEEN_DEPTH

    gen = torch.Generator().manual_seed(3)
    H, W = 24, 48
    K = torch.tensor([[[40.0, 0, 23.5], [0, 40.0, 11.5], [0, 0, 1]]])
    T = torch.eye(4)[None]
    T[0, 0, 3] = -0.5  # the source sits 0.5 m to the right: a wall at 10 m shifts 2 px
    depth = torch.full((1, 1, H, W), 10.0)
    src = torch.rand(1, 3, H, W, generator=gen)
    grid, plain_valid = warp_grid(depth, K, K, T, (H, W))
    src_depth = torch.full((1, 1, H, W), 10.0)
    src_depth[..., 20:31] = 2.0  # a post 2 m in front of the source, across columns 20-30
    _, valid = _warp_masked(src, depth, K, K, T, None, 0, src_depth, 0.05)
    u = (grid[0, ..., 0] + 1) * (W - 1) / 2  # the source column each target pixel lands on
    hidden = (u > 20) & (u < 30)
    assert plain_valid[0, 0][hidden].min() == 1  # the plain warp keeps them
    assert valid[0, 0][hidden].max() == 0
    clear = (u < 19) | (u > 31)
    assert torch.equal(valid[0, 0][clear], plain_valid[0, 0][clear])
    _, wall_valid = _warp_masked(src, depth, K, K, T, None, 0, torch.full_like(src_depth, 10.0), 0.05)
    assert torch.equal(wall_valid, plain_valid)  # the wall itself is never "occluded" by its own depth

    target = torch.rand(1, 3, H, W, generator=gen)
    args = (target, src, depth, K, K, T, torch.tensor([0]), 1)
    plain = spatial_loss(*args)
    assert spatial_loss(*args, source_depths=torch.full_like(src_depth, UNSEEN_DEPTH), occlusion_margin=0.05) == plain
    assert spatial_loss(*args, source_depths=src_depth, occlusion_margin=0.05) != plain


def test_without_the_auto_mask_every_pixel_s_reprojection_counts():
    """train.automask false: pixels whose unwarped context matches better are no longer left out.
    Frames that do not change (a scene that moves with the camera) under a pose that claims 1 m of
    travel: the auto-mask keeps only the identity's zero error; without it the wrong warp is paid."""
    from sesc_ros.method.losses.view_synthesis import temporal_loss

    torch.manual_seed(0)
    img = F.avg_pool2d(torch.rand(1, 3, 48, 64), 3, 1, 1)
    K = torch.tensor([[[40.0, 0, 32], [0, 40, 24], [0, 0, 1]]])
    depth = torch.full((1, 1, 48, 64), 5.0)
    moved = torch.eye(4)[None].clone()
    moved[0, 2, 3] = 1.0
    still = torch.eye(4)[None]

    def loss(pose, automask):
        return float(temporal_loss(img, [img, img], depth, K, [pose, pose], automask=automask))

    assert loss(moved, True) < 1e-4
    assert loss(moved, False) > 100 * max(loss(still, False), 1e-4)
