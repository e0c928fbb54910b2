"""Small convergence checks with ground truth (CI-sized): photometric stage-3 terms recover
translation when depth and ego-motion are good."""

import numpy as np
import pytest
import torch

from sesc_ros.config import config_from_dict
from sesc_ros.method.model import Forward, SescModel
from sesc_ros.method.rig import LearnableRig
from sesc_ros.sample import Sample, collate
from sesc_ros.sim.ground_truth_motion import camera_motion
from sesc_ros.sim.render import Renderer
from sesc_ros.sim.rigs import stereo
from sesc_ros.sim.trajectory import make_trajectory
from sesc_ros.sim.world import build_world


def _render_stereo(rig, seed, times=(1.5, 3.5)):
    """Samples (true K, unit distances), true depth at t and true ego-motion of a stereo rig."""
    W, H = rig.cameras[0].width, rig.cameras[0].height
    traj = make_trajectory('urban', 8.0, seed=seed)
    renderer = Renderer(build_world(traj, seed=seed))
    samples, depths, motion = [], [], []
    for t0 in times:
        imgs = np.zeros((2, 3, H, W, 3), np.uint8)
        depth = np.zeros((2, 1, H, W), np.float32)
        for i, cam in enumerate(rig.cameras):
            for j, k in enumerate((-1, 0, 1)):
                img, d = renderer.render(cam, traj.pose(t0 + 0.1 * k) @ cam.T_base_cam)
                imgs[i, j] = (img * 255 + 0.5).astype(np.uint8)
                if k == 0:
                    depth[i, 0] = np.where(d > 0, d, 1000.0)
        samples.append(Sample(imgs, np.stack([c.K for c in rig.cameras]), np.ones((2, 2)), 0, 9.0, 0.1))
        depths.append(depth)
        motion.append(camera_motion(rig, traj, t0, 0.1))
    return samples, depths, motion


@pytest.fixture(scope='module')
def stereo_scene():
    rig = stereo(192, 64)
    samples, depths, motion = _render_stereo(rig, seed=4, times=(1.5, 3.5, 5.5))
    return rig, samples, np.concatenate(depths), np.stack(motion)


def test_spatial_loss_with_true_depth_recovers_translation(stereo_scene):
    torch.manual_seed(0)
    rig, samples, depth, motion = stereo_scene
    cams = [{'name': 'left', 'neighbors': ['right']}, {'name': 'right', 'neighbors': ['left']}]
    cfg = config_from_dict({'cameras': cams,
                            'model': {'height': 64, 'width': 192, 'scales': 1}})
    gt = rig.extrinsics()
    start = gt['right'].copy()
    start[:3, 3] += np.array([0.08, -0.05, 0.06])  # 11 cm off
    model = SescModel(cfg, LearnableRig(['left', 'right'], 'left', prior={'right': start}))
    batch = collate(samples, torch.device('cpu'))
    out = Forward([torch.from_numpy(depth)], torch.from_numpy(motion).float())
    opt = torch.optim.Adam(model.rig.parameters(), lr=3e-3)
    for _ in range(100):
        loss = model.losses(batch, out, frozenset({'spatial'}))['spatial']
        opt.zero_grad()
        loss.backward()
        opt.step()
    err = np.linalg.norm(model.rig.as_numpy()['right'][:3, 3] - gt['right'][:3, 3])
    assert err < 0.03, err


def test_learned_intrinsics_recover_a_wrong_focal_length(stereo_scene):
    """SESC(I): CameraInfo focal lengths 6% too long; with true depth and ego-motion, the temporal and
    spatial photometric terms pull the learned corrections back to the true focal lengths."""
    torch.manual_seed(0)
    rig, samples, depth, motion = stereo_scene
    cams = [{'name': 'left', 'neighbors': ['right']}, {'name': 'right', 'neighbors': ['left']}]
    cfg = config_from_dict({'cameras': cams, 'model': {'height': 64, 'width': 192, 'scales': 1},
                            'train': {'learn_intrinsics': True}})
    wrong = [Sample(s.images, s.K * np.array([[1.06], [1.06], [1.0]]), s.dist, s.stamp_ns, s.speed, s.yaw_rate)
             for s in samples]
    model = SescModel(cfg, LearnableRig(['left', 'right'], 'left', prior=rig.extrinsics()))
    batch = collate(wrong, torch.device('cpu'))
    out = Forward([torch.from_numpy(depth)], torch.from_numpy(motion).float())
    true_fx = samples[0].K[:, 0, 0]
    before = model.intrinsics(batch.K)[0, :, 0, 0].detach().numpy()
    assert np.allclose(before / true_fx, 1.06)  # zero corrections: exactly the CameraInfo
    opt = torch.optim.Adam([model.intrinsics_delta], lr=5e-3)
    # 120 steps: where the correction settles (1.003 of the true focal length). At 40 it is still on
    # its way: 1.026 with the spatial term's every row (the default since session 33), 1.011 with the
    # bottom quarter cropped, which goes on to overshoot to 0.987 (docs/benchmarks.md "Session 33")
    for _ in range(120):
        terms = model.losses(batch, out, frozenset({'temporal', 'spatial'}))
        opt.zero_grad()
        (terms['temporal'] + terms['spatial']).backward()
        opt.step()
    fx = model.intrinsics(batch.K)[0, :, 0, 0].detach().numpy()
    assert np.all(np.abs(fx / true_fx - 1) < 0.015), fx / true_fx
    cfg.train.learn_intrinsics = False  # off: the corrections are ignored, the CameraInfo is used as is
    assert torch.equal(model.intrinsics(batch.K), batch.K)


def test_per_sequence_residuals_fit_two_rigs_that_differ(stereo_scene):
    """Two drives whose right cameras sit 16 cm apart (say, two cars of a fleet): one shared rig
    cannot fit both, the shared rig plus a residual per sequence fits each to < 3 cm."""
    import dataclasses

    rig_a = stereo_scene[0]
    right = rig_a.cameras[1]
    T = right.T_base_cam.copy()
    T[:3, 3] += T[:3, :3] @ np.array([0.16, 0.0, 0.0])  # 16 cm further out along the camera's x
    rig_b = dataclasses.replace(rig_a, cameras=(rig_a.cameras[0], dataclasses.replace(right, T_base_cam=T)))
    data = [(rig_a, _render_stereo(rig_a, seed=4)), (rig_b, _render_stereo(rig_b, seed=4))]
    samples = [dataclasses.replace(s, sequence=q) for q, (_, (ss, _, _)) in enumerate(data) for s in ss]
    depth = torch.from_numpy(np.concatenate([d for _, (_, dd, _) in data for d in dd]))
    motion = torch.from_numpy(np.stack([m for _, (_, _, mm) in data for m in mm])).float()
    truth = [r.extrinsics()['right'] for r in (rig_a, rig_b)]
    start = (truth[0] + truth[1]) / 2  # the shared rig starts half-way
    cams = [{'name': 'left', 'neighbors': ['right']}, {'name': 'right', 'neighbors': ['left']}]
    batch = collate(samples, torch.device('cpu'))
    out = Forward([depth], motion)
    errors = {}
    for residuals in (False, True):
        torch.manual_seed(0)
        cfg = config_from_dict({'cameras': cams, 'model': {'height': 64, 'width': 192, 'scales': 1},
                                'train': {'sequence_residuals': residuals, 'sequence_residual_weight': 1e-3}})
        model = SescModel(cfg, LearnableRig(['left', 'right'], 'left', prior={'right': start},
                                            sequences=2 if residuals else 1))
        opt = torch.optim.Adam(model.rig.parameters(), lr=5e-3)
        for _ in range(100 if residuals else 30):  # without residuals it settles on one drive early
            terms = model.losses(batch, out, frozenset({'spatial'}))
            loss = terms['spatial'] + terms.get('sequence_residual', 0.0)
            opt.zero_grad()
            loss.backward()
            opt.step()
        per_seq = model.rig.sequence_extrinsics() or [model.rig.as_numpy()] * 2
        errors[residuals] = [float(np.linalg.norm(per_seq[q]['right'][:3, 3] - truth[q][:3, 3])) for q in (0, 1)]
    assert max(errors[False]) > 0.05, errors  # one rig for both: at least one drive stays off
    assert max(errors[True]) < 0.03, errors
