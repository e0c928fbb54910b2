"""Faults of a running vehicle: a bag looped with use_sim_time (the clock jumps back), an image flood
or a silent reference camera (bounded memory, counted), a camera or the odometry going silent and a
trainer that raises (diagnostics say which, the node stays up and keeps the last good extrinsics)."""

import time

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticStatus

from sesc_ros.config import load_config
from sesc_ros.ingest.pipeline import MAX_PENDING, IngestPipeline

K = np.array([[50.0, 0, 31.5], [0, 50.0, 31.5], [0, 0, 1]])
IMG = np.zeros((64, 64, 3), np.uint8)


def _drive(pipe, start_ns, frames=20, period=100_000_000, speed=8.0):
    for j in range(frames * 5 + 10):  # 50 Hz odometry from before the first frame
        pipe.add_velocity(start_ns - period + j * 20_000_000, speed, 0.05)
    for i in range(frames):
        for cam in ('a', 'b'):
            pipe.add_image(cam, start_ns + i * period, IMG)


def _pipeline(samples):
    cfg = load_config(None, ['model.height=64', 'model.width=64'])
    pipe = IngestPipeline(['a', 'b'], 'a', cfg.ingest, samples.append)
    pipe.set_intrinsics('a', K)
    pipe.set_intrinsics('b', K)
    return pipe


def test_a_looped_bag_restarts_ingest_cleanly():
    samples = []
    pipe = _pipeline(samples)
    _drive(pipe, 10**18)
    first = len(samples)
    assert first > 10
    _drive(pipe, 10**18)  # the same stamps again: the bag looped
    pipe.finish()
    assert pipe.stats.clock_jumps >= 1
    assert len(samples) == 2 * first  # the second pass trains as much as the first
    assert pipe.stats.dropped.get('out_of_order', 0) == 0
    for s in samples:  # no triplet spans the jump: every interval positive and one frame long
        d = np.asarray(s.dist)
        assert (d > 0).all() and np.allclose(d, 0.8, rtol=0.05)


def test_an_image_flood_or_a_silent_reference_stays_bounded_and_counted():
    samples = []
    pipe = _pipeline(samples)
    for i in range(5000):  # camera b floods, the reference camera a never publishes
        pipe.add_image('b', 10**18 + i * 1_000_000, IMG)
    assert max(len(q) for q in pipe._pending.values()) <= MAX_PENDING
    assert pipe.stats.dropped['unmatched'] == 5000 - MAX_PENDING and not samples


def test_node_diagnostics_name_the_fault_and_the_node_stays_up(tmp_path):
    from nodetools import node_params

    from sesc_ros.ros.diagnostics import trainer_diagnostics
    from sesc_ros.ros.node import CalibratorNode

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        params = node_params([f'node.save_dir={tmp_path}', 'node.min_samples=1', 'node.tf_wait_s=0.0'])
        node = CalibratorNode(context=ctx, parameter_overrides=params)
        now = time.monotonic()

        def levels():
            d = trainer_diagnostics(node, node.trainer.snapshot())
            return {s.name.split(': ', 1)[-1]: (s.level, s.message) for s in d.status}

        node.last_image = {n: now for n in node.names}
        node.last_velocity = (8.0, now)
        node.preparers = dict.fromkeys(node.names)
        assert levels()['trainer'][0] == DiagnosticStatus.OK
        node.last_image['back'] = now - 60  # one camera stopped: that camera STALE, the others go on
        got = levels()
        assert got['camera back'][0] == DiagnosticStatus.STALE and got['camera front'][0] == DiagnosticStatus.OK
        assert got['trainer'][0] == DiagnosticStatus.OK
        node.last_velocity = (8.0, now - 60)  # odometry silent: WARN, and why it matters
        assert levels()['trainer'][0] == DiagnosticStatus.WARN and 'no odometry' in levels()['trainer'][1]
        node.last_velocity = (8.0, time.monotonic())
        before = node.trainer.snapshot().extrinsics

        def boom():
            raise RuntimeError('injected trainer fault')

        node.trainer.step = boom  # the trainer thread runs it once a sample is buffered
        from conftest import dummy_sample

        node.buffer.append(dummy_sample(len(node.names), height=64, width=96))
        deadline = time.monotonic() + 10
        while node.thread.error is None and time.monotonic() < deadline:
            time.sleep(0.05)
        level, message = levels()['trainer']
        assert level == DiagnosticStatus.ERROR and 'injected trainer fault' in message
        assert node.thread._thread.is_alive()  # the node and its trainer thread stay up
        after = node.trainer.snapshot().extrinsics
        assert all(np.array_equal(before[n], after[n]) for n in node.names)  # last good extrinsics kept

        # ~/reset answers at once (the executor never waits for the step in flight) and a fresh
        # trainer takes over from the prior
        from std_srvs.srv import Trigger

        failed, failed_thread = node.trainer, node.thread
        t0 = time.monotonic()
        reply = node._on_reset(Trigger.Request(), Trigger.Response())
        assert reply.success and time.monotonic() - t0 < 0.5, reply.message
        deadline = time.monotonic() + 30
        while node.trainer is None and time.monotonic() < deadline:
            time.sleep(0.05)
        assert node.trainer is not None and node.trainer is not failed and node.thread.error is None
        assert node.trainer.global_step == 0 and not failed_thread.alive
        node.shutdown()
        node.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)
