"""The calibration picture: right extrinsics line the neighbour's image up with the target, wrong
ones visibly do not; the node renders /sesc/overlay only while someone subscribes."""

import time

import numpy as np
import pytest
import rclpy
import torch
import yaml
from conftest import dummy_sample
from nodetools import FRAMES, SAMPLE, node_params, wait_for
from rclpy.executors import SingleThreadedExecutor
from sensor_msgs.msg import Image

from sesc_ros.outputs.groundtruth import read_ground_truth
from sesc_ros.outputs.overlay import TILE, UPSCALE, compose_overlay, overlay_pairs
from sesc_ros.outputs.results import FORMAT
from sesc_ros.ros.executor import spin_in_thread, stop_spinning
from sesc_ros.ros.node import CalibratorNode
from sesc_ros.sim.render import Renderer
from sesc_ros.sim.rigs import ddad6
from sesc_ros.sim.trajectory import make_trajectory
from sesc_ros.sim.world import build_world
from sesc_ros.transforms import small_perturbation


def test_pairs_are_each_overlap_once():
    pairs = overlay_pairs(['a', 'b', 'c'], {'a': ['b', 'c'], 'b': ['a'], 'c': ['a', 'x']})
    assert pairs == [('a', 'b'), ('a', 'c')]


def test_true_extrinsics_line_up_and_wrong_ones_do_not():
    """With the simulator's true depth, the picture's warped tiles match the target where the
    extrinsics are right; 3 degrees off, the mismatch is plain."""
    traj = make_trajectory('urban', 6.0, seed=3)
    renderer = Renderer(build_world(traj, seed=3))
    rig = ddad6(160, 96)
    cams = {c.name: c for c in rig.cameras}
    names = ['front', 'front_left']
    shots = [renderer.render(cams[n], traj.pose(2.0) @ cams[n].T_base_cam) for n in names]
    imgs = torch.stack([torch.from_numpy(np.ascontiguousarray(img)).float().permute(2, 0, 1) for img, _ in shots])
    if imgs.max() > 1.0:
        imgs = imgs / 255.0
    depth = {0: torch.from_numpy(np.where(shots[0][1] > 0, shots[0][1], 1e5)).float()[None, None]}
    K = torch.stack([torch.from_numpy(cams[n].K).float() for n in names])
    E = rig.extrinsics()
    target = np.repeat(np.repeat((imgs[0].permute(1, 2, 0).numpy() * 255).astype(np.float32), UPSCALE, 0),
                       UPSCALE, 1)

    def picture(extrinsics):
        pic = compose_overlay(imgs, depth, K, extrinsics, names, [('front', 'front_left')])
        assert pic.shape == (96 * UPSCALE, 160 * UPSCALE, 3) and pic.dtype == np.uint8
        return pic.astype(np.float32)

    good = picture(E)
    bad = picture({**E, 'front_left': small_perturbation(np.random.default_rng(0), 3.0, 0.0) @ E['front_left']})
    # where the neighbour's view shows in the right picture: tiles that differ from the target
    # darkened (the "nothing to show" fill), below the label
    dark = (target * 0.35).astype(np.uint8).astype(np.float32)
    yy, xx = np.mgrid[0:good.shape[0], 0:good.shape[1]] // (TILE * UPSCALE)
    shown = ((yy + xx) % 2 == 1) & (np.abs(good - dark).max(-1) > 2)
    shown[:24] = False
    assert 0.02 < shown.mean() < 0.25  # front and front_left overlap by about a fifth of the image
    err_good = float(np.abs(good - target)[shown].mean())
    err_bad = float(np.abs(bad - target)[shown].mean())
    assert err_good < 6.0 and err_bad > 1.5 * err_good, (err_good, err_bad)  # measured: 3.2 and 6.3


def test_node_renders_overlay_only_while_subscribed(tmp_path):
    gt = read_ground_truth(SAMPLE / 'ground_truth.yaml').extrinsics()
    doc = {'format': FORMAT, 'reference': 'front',
           'cameras': [{'name': n, 'T_cam_from_ref': gt[n].tolist()} for n in FRAMES]}
    (tmp_path / 'calibration.yaml').write_text(yaml.safe_dump(doc))
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = CalibratorNode(context=ctx, parameter_overrides=node_params(
        [f'node.save_dir={tmp_path}', f'ingest.prior_file={tmp_path}', 'ingest.lever_arm=false',
         'node.min_samples=1000', 'node.publish_rate_hz=20.0', 'node.overlay_rate_hz=5.0']))
    spin_thread, executor = spin_in_thread(node, ctx)
    try:
        node.buffer.append(dummy_sample(len(FRAMES), height=64, width=96))
        time.sleep(1.0)
        assert node.overlays_published == 0 and node._overlay_job is None  # nobody watching: nothing rendered
        got: list[Image] = []
        viewer = rclpy.create_node('sesc_overlay_viewer', context=ctx)
        sub = viewer.create_subscription(Image, '/sesc/overlay', got.append, 1)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(viewer)
        assert wait_for(lambda: got, 20, poll=lambda: ex.spin_once(timeout_sec=0.1))
        pairs = len(node.overlay_pairs)
        assert pairs == 6  # the ddad6 ring: each camera overlaps its two neighbours
        assert got[0].encoding == 'rgb8' and got[0].width == 96 * UPSCALE
        assert got[0].height == pairs * 64 * UPSCALE + 2 * (pairs - 1) and got[0].header.frame_id == 'cam_front'
        viewer.destroy_subscription(sub)
        time.sleep(0.5)  # the last job in flight may still land
        count = node.overlays_published
        time.sleep(1.5)
        assert node.overlays_published == count  # unsubscribed: rendering stopped
        ex.shutdown()
    finally:
        stop_spinning(node, executor, ctx, spin_thread)


@pytest.fixture(autouse=True)
def _few_threads():
    torch.set_num_threads(1)
