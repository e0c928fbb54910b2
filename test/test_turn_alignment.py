"""Each camera's turn about one axis by the odometry's signed angle (method/turn_alignment.py): the
net's axis and sign where it is blind to a turn, the axis from the net's slope or the road's plane."""

import math

import numpy as np
import pytest
import torch
from conftest import dummy_sample
from torch import nn

from sesc_ros.calibrate import describe_turn_alignment
from sesc_ros.config import ConfigError, config_from_dict
from sesc_ros.method.geometry import axis_angle_to_matrix, matrix_to_axis_angle
from sesc_ros.method.model import SescModel
from sesc_ros.method.rig import LearnableRig
from sesc_ros.method.turn_alignment import estimate, net_axes, road_normals
from sesc_ros.sample import collate


class FixedPoseNet(nn.Module):
    """A pose net that predicts one rotation vector and a forward step for every pair."""

    def __init__(self, aa: list[float]) -> None:
        super().__init__()
        self.aa = torch.tensor(aa)

    def forward(self, earlier: torch.Tensor, later: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        M = earlier.shape[0]
        return self.aa.expand(M, 3).clone(), torch.tensor([0.0, 0.0, -1.0]).expand(M, 3).clone()


def _angle_deg(a: torch.Tensor, b: torch.Tensor) -> float:
    return math.degrees(math.acos(min(1.0, float((a @ b).abs() / a.norm() / b.norm()))))


def test_a_net_blind_to_a_turn_turns_the_odometrys_way_about_its_axis(tiny_config):
    cams = [{'name': 'a'}, {'name': 'b'}]
    model = SescModel(tiny_config(cams), LearnableRig(['a', 'b'], 'a')).eval()
    # the odometry turned 1.7 deg left over each interval; the net saw 0.03 deg, the wrong way and tilted
    model.pose_net = FixedPoseNet([0.0002, -0.0005, 0.0001])
    sample = dummy_sample(2)
    turn = math.radians(1.7)
    sample.turn = np.full((2, 2), turn)
    sample.motion = np.zeros((2, 2, 4), np.float32)
    sample.motion[..., 0], sample.motion[..., 3] = 0.9, turn
    batch = collate([sample], torch.device('cpu'))
    axis = torch.tensor([0.0, 1.0, 0.0])  # aa ~ yaw * axis: a left turn is +y here
    with torch.no_grad():
        plain = matrix_to_axis_angle(model.predict_poses(batch)[..., :3, :3].double())
        model.turn_axes = axis.repeat(2, 1)
        aligned = matrix_to_axis_angle(model.predict_poses(batch)[..., :3, :3].double())
    later = aligned[0, :, 1]  # T_{t+1 <- t}, per camera
    assert torch.allclose(later[:, 1], torch.full((2,), turn, dtype=later.dtype), rtol=1e-4)  # the odometry's way
    assert torch.allclose(later[:, [0, 2]], torch.tensor([[0.0002, 0.0001]] * 2, dtype=later.dtype), atol=1e-6)
    assert torch.allclose(aligned[0, :, 0], -later, atol=1e-6)  # T_{t-1 <- t}: the same turn backwards
    # without the axis, the angle scaling keeps the net's sign: the full angle the wrong way
    assert (plain[0, :, 1, 1] < -0.9 * turn).all()
    # a camera without an axis (a zero row) keeps the plain scaling
    model.turn_axes = torch.stack([axis, torch.zeros(3)])
    with torch.no_grad():
        mixed = matrix_to_axis_angle(model.predict_poses(batch)[..., :3, :3].double())
    assert torch.allclose(mixed[0, 0], aligned[0, 0], atol=1e-9) and torch.allclose(mixed[0, 1], plain[0, 1], atol=1e-9)


def test_the_axis_is_the_slope_on_the_signed_yaw_though_the_net_is_blind_to_the_sharpest_turns():
    g = torch.Generator().manual_seed(0)
    true_axis = torch.tensor([0.03, 0.998, -0.05], dtype=torch.float64)
    true_axis = true_axis / true_axis.norm()
    M = 200
    yaw = torch.randn(M, 1, generator=g).double() * 0.01
    aa = 0.8 * yaw[..., None] * true_axis + 2e-4 * torch.randn(M, 1, 3, generator=g).double()
    sharp = torch.arange(M) % 10 == 0  # a tenth of the intervals: 1.7 deg turned, 0.03 deg seen, any way
    yaw[sharp] = math.radians(1.7) * torch.sign(torch.randn(int(sharp.sum()), 1, generator=g)).double()
    aa[sharp] = 5e-4 * torch.randn(int(sharp.sum()), 1, 3, generator=g).double()
    axes, facts = estimate(aa, yaw, 'net')
    assert _angle_deg(axes[0], true_axis) < 0.5
    assert float(axes[0] @ true_axis) > 0  # the sign: aa ~ yaw * axis
    assert facts[0].source == 'net'
    # a net that never turns with the odometry gives no axis
    assert float(net_axes(torch.zeros(M, 1, 3), yaw).norm()) == 0.0
    axes, facts = estimate(torch.zeros(M, 1, 3).double(), yaw, 'net')
    assert float(axes.norm()) == 0.0 and facts[0].source == 'none'


def _road_depth(up: torch.Tensor, height: float, K: torch.Tensor, H: int, W: int) -> torch.Tensor:
    """z-depth of the plane ``up . X = -height`` (camera frame) at each pixel, 0 above the horizon."""
    v, u = torch.meshgrid(torch.arange(H, dtype=torch.float64), torch.arange(W, dtype=torch.float64), indexing='ij')
    rays = torch.linalg.inv(K) @ torch.stack([u.reshape(-1), v.reshape(-1), torch.ones(H * W, dtype=torch.float64)])
    down = up @ rays  # < 0: the ray meets the road
    return torch.where(down < 0, -height / down, torch.zeros_like(down)).reshape(H, W)


def test_the_road_normal_is_the_plane_of_the_bottom_rows_and_a_wall_there_does_not_move_it():
    H, W = 64, 96
    K = torch.tensor([[80.0, 0.0, 47.5], [0.0, 80.0, 31.5], [0.0, 0.0, 1.0]], dtype=torch.float64)
    up = axis_angle_to_matrix(torch.tensor([math.radians(2.0), 0.0, math.radians(0.7)], dtype=torch.float64)) \
        @ torch.tensor([0.0, -1.0, 0.0], dtype=torch.float64)  # camera pitched 2 deg, rolled 0.7
    depth = _road_depth(up, 1.6, K, H, W).repeat(3, 2, 1, 1)  # (B, N, H, W)
    depth[:, 0, 40:, :20] = 3.0  # camera 0: a wall 3 m ahead in a fifth of its bottom rows
    normals = road_normals(depth.float(), K.expand(3, 2, 3, 3), None, 0.3)
    for i in range(2):
        n, h, share = normals[i]
        assert _angle_deg(n, up) < 0.05 and h == pytest.approx(1.6, rel=1e-3)
        assert float(n @ up) > 0  # towards the camera
    assert normals[0][2] < 0.9 and normals[1][2] > 0.99
    # the road's normal replaces the net's axis (signed like it) within MAX_TILT_DEG of it
    net = axis_angle_to_matrix(torch.tensor([0.0, 0.0, math.radians(2.5)], dtype=torch.float64)) @ -up
    yaw = torch.linspace(-0.02, 0.02, 50, dtype=torch.float64)[:, None].expand(50, 2)
    axes, facts = estimate(yaw[..., None] * net, yaw, 'road', depth.float(), K.expand(3, 2, 3, 3), None, 0.3)
    assert _angle_deg(axes[0], up) < 0.05 and float(axes[0] @ net) > 0
    assert facts[0].source == 'road' and facts[0].tilt_deg == pytest.approx(2.5, abs=0.05)
    # a plane further than that from the net's turning is not the road: the net's axis stays
    net = axis_angle_to_matrix(torch.tensor([0.0, 0.0, math.radians(9.0)], dtype=torch.float64)) @ -up
    axes, facts = estimate(yaw[..., None] * net, yaw, 'road', depth.float(), K.expand(3, 2, 3, 3), None, 0.3)
    assert facts[1].source == 'net' and 'deg from the turning' in facts[1].reason
    assert _angle_deg(axes[1], net) < 1e-6


def test_align_turns_is_net_road_or_off():
    with pytest.raises(ConfigError, match='align_turns'):
        config_from_dict({'train': {'align_turns': 'yes'}})
    with pytest.raises(ConfigError, match='align_turns_rows'):
        config_from_dict({'train': {'align_turns': 'road', 'align_turns_rows': 0.0}})


def _turning_sample(seed: int, yaw: float):
    sample = dummy_sample(2, seed=seed)
    sample.turn = np.full((2, 2), abs(yaw))
    sample.motion = np.zeros((2, 2, 4), np.float32)
    sample.motion[..., 0], sample.motion[..., 3] = 0.9, yaw
    return sample


def test_only_the_polish_turns_about_the_axes_estimated_at_its_start(tiny_config):
    from sesc_ros.ingest.sample_buffer import SampleBuffer
    from sesc_ros.method.trainer import Trainer

    cams = [{'name': 'a', 'neighbors': ['b']}, {'name': 'b', 'neighbors': ['a']}]
    cfg = tiny_config(cams, {'skip_stages': ['monodepth', 'rotation', 'extrinsics'], 'checkpoint_every': 0,
                             'stages': {'end_to_end': {'steps': 1}, 'polish': {'steps': 1}}})
    assert cfg.train.align_turns == 'net'  # the default
    samples = SampleBuffer(10**9)  # the live node's source: its indices wrap round
    for i in range(6):
        samples.append(_turning_sample(i, 0.02 * (-1) ** i))
    tr = Trainer(cfg, ['a', 'b'], samples)
    tr.step()  # stage 4 trains the pose net: its own axis
    assert tr.stages[0].name == 'end_to_end' and tr.model.turn_axes is None
    tr.step()  # the polish
    axes = tr.model.turn_axes
    assert axes is not None and torch.allclose(axes.norm(dim=-1), torch.ones(2, dtype=axes.dtype))
    end = tr.stage_ends[-1]
    assert end['stage'] == 'polish' and set(end['turn_alignment']) == {'a', 'b'}
    assert all(f['source'] == 'net' for f in end['turn_alignment'].values())
    line = describe_turn_alignment('polish', end['turn_alignment'])
    assert line.count("the net's mean axis") == 2 and '% of the turns the other way' in line
    train = {'skip_stages': ['monodepth', 'rotation', 'extrinsics', 'end_to_end'], 'checkpoint_every': 0,
             'stages': {'polish': {'steps': 1}}}
    plain = Trainer(tiny_config(cams, {**train, 'align_turns': ''}), ['a', 'b'], samples)
    plain.step()
    assert plain.model.turn_axes is None and 'turn_alignment' not in plain.stage_ends[-1]


def test_under_torchrun_every_rank_turns_about_the_axes_of_all_ranks_samples(tiny_config):
    """Each rank holds its own share of the samples; with ``gather`` (DistContext.gather_rows) the fit
    pools every rank's rows, so the ranks' axes are the single-process fit over the union, and a rank
    without a moving sample still joins the collective (else the others would wait on it)."""
    from sesc_ros.method.trainer import Trainer
    from sesc_ros.method.turn_alignment import estimate_for_model

    cams = [{'name': 'a', 'neighbors': ['b']}, {'name': 'b', 'neighbors': ['a']}]
    samples = [_turning_sample(i, 0.01 * (i + 1) * (-1) ** (i // 2)) for i in range(8)]
    model = Trainer(tiny_config(cams, {'checkpoint_every': 0}), ['a', 'b'], samples).model
    device = torch.device('cpu')
    share_0, share_1 = samples[0::2], samples[1::2]

    def keep_in(calls: list[torch.Tensor]):  # a rank's own rows, as it hands them to the collective
        return lambda x: calls.append(x) or x

    rows_1: list[torch.Tensor] = []
    estimate_for_model(model, share_1, device, 'net', 0.3, gather=keep_in(rows_1))
    assert [r.shape[0] for r in rows_1] == [2 * len(share_1)] * 2  # rotations and yaws, two pairs a sample

    def gather_from(ranks_after: list[torch.Tensor]):
        later = iter(ranks_after)
        return lambda x: torch.cat([x, next(later)])

    pooled, _ = estimate_for_model(model, share_0, device, 'net', 0.3, gather=gather_from(rows_1))
    whole, _ = estimate_for_model(model, samples, device, 'net', 0.3)
    alone, _ = estimate_for_model(model, share_0, device, 'net', 0.3)
    assert torch.allclose(pooled, whole, atol=1e-6)
    assert not torch.allclose(alone, whole, atol=1e-3)  # without pooling rank 0 would turn about its own
    empty, _ = estimate_for_model(model, [], device, 'net', 0.3, gather=gather_from(rows_1))
    on_1, _ = estimate_for_model(model, share_1, device, 'net', 0.3)
    assert torch.allclose(empty, on_1, atol=1e-6)
    assert estimate_for_model(model, [], device, 'net', 0.3) is None
    calls: list[torch.Tensor] = []
    estimate_for_model(model, share_0, device, 'road', 0.3, gather=keep_in(calls))
    assert [c.dim() for c in calls] == [3, 2, 4, 4]  # road pools the depth and intrinsics as well
