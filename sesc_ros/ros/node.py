"""The `calibrator` rclpy node: decode-and-enqueue callbacks, a background trainer, a publish timer.

Callbacks only decode and enqueue into the shared ingest pipeline; a background thread runs the
curriculum; a timer publishes the latest snapshot on /sesc/extrinsics (and /tf_static when asked)
and /diagnostics. The rig's start comes from a prior file, the parameters and the latched
/tf_static tree (robot_state_publisher); training waits until it is known or ``node.tf_wait_s``
says none will come. The entry point (`ros2 run sesc_ros calibrator`) is in main.py, which
answers --help without importing this.
"""

from __future__ import annotations

import collections
import gc
import sys
import threading
import time
from dataclasses import replace

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import TransformStamped
from nav_msgs.msg import Odometry
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import CameraInfo, CompressedImage, Image
from std_srvs.srv import Trigger

from ..ingest.decode import (
    DecodeError,
    ImagePreparer,
    decode_camera_info,
    decode_velocity,
    odometry_frame,
    stamp_ns,
)
from ..ingest.pipeline import IngestPipeline
from ..ingest.rig_prior import RigPrior, choose_rig_prior, needs_tree, tree_complete
from ..ingest.sample_buffer import SampleBuffer
from ..ingest.tf_tree import Edges, add_transforms
from ..method.curriculum import hires_factor
from ..method.trainer import Trainer
from ..method.trainer_thread import TrainerThread
from ..outputs.overlay import overlay_pairs, render_overlay
from ..outputs.results import describe_prior, load_prior, write_results
from ..transforms import quaternion_from_matrix
from .diagnostics import trainer_diagnostics
from .parameters import declare_config

try:
    from tf2_msgs.msg import TFMessage
except ImportError:  # not shipped as a PyPI wheel; present on every real ROS 2 install
    TFMessage = None


class CalibratorNode(Node):
    def __init__(self, **kwargs) -> None:
        super().__init__('calibrator', **kwargs)
        self.cfg = declare_config(self)
        # the trainer thread holds the GIL between torch ops; with Python's default 5 ms switch
        # interval every callback waits that long per GIL hand-over and DDS queues overflow
        sys.setswitchinterval(self.cfg.node.gil_switch_ms * 1e-3)
        if not self.cfg.cameras:
            raise ValueError('parameter cameras.names is empty: configure the rig (see config/ddad6.yaml)')
        self.names = [c.name for c in self.cfg.cameras]
        self.frame = {c.name: c.frame_id for c in self.cfg.cameras}
        self.reference = self.cfg.reference_name
        self.buffer = SampleBuffer(int(self.cfg.ingest.max_buffer_mb * 1e6), self.cfg.ingest.buffer_policy)
        self.pipeline: IngestPipeline | None = None  # built once the rig's start (and lever arms) is known
        self.preparers: dict[str, ImagePreparer] = {}
        self.hires = hires_factor(self.cfg.train)  # a second image resolution the curriculum asks for (1: none)
        self.last_image: dict[str, float] = {}
        self.last_velocity: tuple[float, float] | None = None  # (speed, wall time)
        self.callback_seconds: collections.deque[float] = collections.deque(maxlen=100_000)  # image callbacks
        self.file_prior: dict[str, np.ndarray] | None = None
        if self.cfg.ingest.prior_file:
            self.file_prior, missing = load_prior(self.cfg.ingest.prior_file, self.reference, self.names)
            self.get_logger().info(describe_prior(self.cfg.ingest.prior_file, missing))
        self.rig_prior: RigPrior | None = None
        self.prior: dict[str, np.ndarray] | None = None
        self.trainer: Trainer | None = None
        self.thread: TrainerThread | None = None
        self.tf_edges: Edges = {}
        self.odom_frame = ''
        self.awaiting = collections.Counter()  # messages that arrived before the rig's start was known
        self._started_at = time.monotonic()
        self.start_error = ''
        self.sub_tf = None
        if needs_tree(self.cfg, self.names, self.file_prior) and self.cfg.node.tf_wait_s > 0:
            if TFMessage is None:
                self.get_logger().warn(f'tf2_msgs is not installed: no prior or lever arms from {self.cfg.tf_topic}')
            else:  # latched by every static broadcaster: depth for many of them
                self.sub_tf = self.create_subscription(TFMessage, self.cfg.tf_topic, self._on_tf, QoSProfile(
                    depth=100, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL))
                self.get_logger().info(f'waiting up to {self.cfg.node.tf_wait_s:.1f} s for the rig on '
                                       f'{self.cfg.tf_topic}')
        self._maybe_settle(background=False)
        qos_in = qos_profile_sensor_data if self.cfg.node.input_qos == 'sensor_data' else QoSProfile(
            depth=50, reliability=ReliabilityPolicy.RELIABLE)  # deep enough for a bag replayed reliably
        for cam in self.cfg.cameras:
            compressed = cam.image_topic.endswith('/compressed')
            self.create_subscription(CompressedImage if compressed else Image, cam.image_topic,
                                     lambda m, n=cam.name, c=compressed: self._on_image(n, m, c), qos_in)
            self.create_subscription(CameraInfo, cam.info_topic, lambda m, n=cam.name: self._on_info(n, m), qos_in)
        odom_type = Odometry
        if self.cfg.odometry_type.endswith('TwistStamped'):
            from geometry_msgs.msg import TwistStamped
            odom_type = TwistStamped
        self.create_subscription(odom_type, self.cfg.odometry_topic, self._on_velocity, qos_in)
        # depth = number of cameras and every publish carries all of them: a late subscriber gets
        # exactly the latest transform of each camera
        latched = QoSProfile(depth=len(self.names), reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.pub_extrinsics = self.create_publisher(TransformStamped, '/sesc/extrinsics', latched)
        self.pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.pub_tf = None
        if self.cfg.node.publish_tf_static:
            if TFMessage is None:
                self.get_logger().error('node.publish_tf_static: tf2_msgs is not installed; /tf_static disabled')
            else:
                self.pub_tf = self.create_publisher(TFMessage, '/tf_static', QoSProfile(
                    depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL))
        # the calibration as a picture (outputs/overlay.py): rendered on the trainer thread between two
        # steps, and only while someone subscribes
        self.pub_overlay = self.create_publisher(Image, '/sesc/overlay', 1)
        self.overlay_pairs = overlay_pairs(self.names, {c.name: list(c.neighbors) for c in self.cfg.cameras})
        self._overlay_job = None
        self._last_overlay = -float('inf')
        self.overlays_published = 0
        self.create_service(Trigger, '~/save', self._on_save)
        self.create_service(Trigger, '~/reset', self._on_reset)
        self._published: np.ndarray | None = None
        self._last_publish = 0.0
        self.timer = self.create_timer(1.0 / self.cfg.node.publish_rate_hz, self._on_timer)

    # ---- the rig's start, then the trainer --------------------------------------------------
    def _maybe_settle(self, background: bool = True) -> None:
        """Fix the rig's start once the tree has what it can give (or the wait is over): the
        pipeline's lever arms and the trainer's prior are set once, before any sample is made.
        ``background``: build the trainer on a thread (from a callback, never block the executor)."""
        if self.pipeline is not None:
            return
        waited = time.monotonic() - self._started_at
        if self.sub_tf is not None and waited < self.cfg.node.tf_wait_s and not tree_complete(
                self.cfg, self.tf_edges, self.odom_frame):
            return
        if self.sub_tf is not None:
            self.destroy_subscription(self.sub_tf)  # the tree is read once: our own /tf_static never loops back
            self.sub_tf = None
        self.rig_prior = choose_rig_prior(self.cfg, self.names, self.tf_edges, self.odom_frame, self.file_prior,
                                          self.cfg.ingest.prior_file)
        self.prior = self.rig_prior.trainer_prior
        for line in self.rig_prior.describe():
            self.get_logger().info(line)
        pipeline = IngestPipeline(self.names, self.reference, self.cfg.ingest, self.buffer.append,
                                  levers=self.rig_prior.levers or None, hires=self.hires)
        for name, prep in self.preparers.items():
            pipeline.set_intrinsics(name, prep.K, prep.hires)
        self.pipeline = pipeline  # samples are buffered from here on
        checkpoint = self.cfg.node.load_on_start
        if background:  # building the networks takes about a second; the executor must keep draining DDS
            threading.Thread(target=self._first_start, args=(checkpoint,), name='sesc-trainer-start',
                             daemon=True).start()
        else:  # in __init__: a bad checkpoint is the constructor's error, as any bad parameter
            self._first_start(checkpoint, raise_errors=True)

    def _first_start(self, checkpoint: str = '', raise_errors: bool = False) -> None:
        """Build and start the trainer (from ``checkpoint`` when given); a failure is the
        constructor's error with ``raise_errors``, else ERROR on /diagnostics with the node up."""
        try:
            self._start_trainer(checkpoint)
        except Exception as exc:  # e.g. a checkpoint of another rig: say so on /diagnostics and the log
            if raise_errors:
                raise
            self.start_error = f'{type(exc).__name__}: {exc}'
            self.get_logger().error(f'the trainer did not start: {self.start_error}')
            return
        self.get_logger().info(f'calibrating {len(self.names)} cameras (reference {self.reference}) on '
                               f'{self.trainer.device}; extrinsics on /sesc/extrinsics')
        # what exists now (modules, networks, imports) lives as long as the node: out of the garbage
        # collector's full passes, which otherwise walk it all and pause every thread, callbacks too
        gc.collect()
        gc.freeze()

    def _on_tf(self, msg) -> None:
        add_transforms(self.tf_edges, msg.transforms)
        self._maybe_settle()

    # ---- trainer lifecycle ------------------------------------------------------------------
    def _start_trainer(self, checkpoint: str = '') -> None:
        cfg = self.cfg
        if not cfg.node.final_uncertainty:  # off unless asked for (it blocks the trainer thread)
            cfg = replace(cfg, train=replace(cfg.train, uncertainty_samples=0))  # the node's own config stays as given
        # one core stays with the callbacks (decode + enqueue) when train.threads is auto
        trainer = Trainer(cfg, self.names, self.buffer, prior=self.prior,
                          checkpoint_dir=self.cfg.node.save_dir, reserve_cores=1)
        trainer.notify = self.get_logger().info  # work between steps that takes a while, a stage's reduced resolution
        note = trainer.start_note()
        if note:
            self.get_logger().warn(note)
        if checkpoint:
            trainer.load_checkpoint(checkpoint)
            self.get_logger().info(f'resumed from {checkpoint} at step {trainer.global_step}')
        refine = self.cfg.train.stages.get(trainer.stages[-1].name)  # the last stage re-opens (the polish)
        steps = 0
        if self.cfg.node.after_convergence == 'refine':
            steps = refine.steps if refine and refine.steps else 300
        thread = TrainerThread(trainer, min_samples=self.cfg.node.min_samples, refine_steps=steps)
        thread.start()
        self.thread, self.trainer = thread, trainer  # the trainer last: callers test it for "started"

    def shutdown(self) -> None:
        if self.thread is not None:
            self.thread.stop()

    # ---- callbacks: decode and enqueue only -------------------------------------------------
    def _on_info(self, name: str, msg) -> None:
        if name in self.preparers:
            return
        try:
            intr = decode_camera_info(msg)
        except DecodeError as exc:
            self.get_logger().warn(f'{name}: {exc}', throttle_duration_sec=5.0)
            return
        self.preparers[name] = ImagePreparer(intr, self.cfg.model.width, self.cfg.model.height, self.hires)
        if self.pipeline is not None:
            self.pipeline.set_intrinsics(name, self.preparers[name].K, self.preparers[name].hires)

    def _on_image(self, name: str, msg, compressed: bool) -> None:
        t0 = time.monotonic()
        self.last_image[name] = t0
        if self.pipeline is None:
            self.awaiting['images'] += 1
            return
        prep = self.preparers.get(name)
        if prep is None:
            self.pipeline.drop('no_camera_info')
            return
        try:
            self.pipeline.add_image(name, stamp_ns(msg), prep.from_message(msg, compressed))
        except DecodeError as exc:
            self.pipeline.drop(exc.reason)
            self.get_logger().warn(f'{name}: {exc}', throttle_duration_sec=5.0)
        self.callback_seconds.append(time.monotonic() - t0)

    def _on_velocity(self, msg) -> None:
        if self.pipeline is None:
            self.odom_frame = self.odom_frame or odometry_frame(msg)
            self.awaiting['velocities'] += 1
            self._maybe_settle()
            return
        try:
            v, w, tilt = decode_velocity(msg, self.cfg.odometry_type)
        except DecodeError as exc:
            self.pipeline.drop(exc.reason)
            return
        self.last_velocity = (v, time.monotonic())
        self.pipeline.add_velocity(stamp_ns(msg), v, w, tilt)

    # ---- outputs ----------------------------------------------------------------------------
    def _transforms(self, snap) -> list:
        stamp = self.get_clock().now().to_msg()
        out = []
        for name in self.names:  # the reference itself too (identity): one message per camera
            pose = np.linalg.inv(snap.extrinsics[name])  # pose of the camera in the reference frame
            q = quaternion_from_matrix(pose[:3, :3])
            msg = TransformStamped()
            msg.header.stamp = stamp
            msg.header.frame_id = self.frame[self.reference]
            msg.child_frame_id = self.frame[name]
            msg.transform.translation.x, msg.transform.translation.y, msg.transform.translation.z = (
                float(v) for v in pose[:3, 3])
            (msg.transform.rotation.x, msg.transform.rotation.y, msg.transform.rotation.z,
             msg.transform.rotation.w) = (float(v) for v in q)
            out.append(msg)
        return out

    def _on_timer(self) -> None:
        self._maybe_settle()
        if self.trainer is None:
            self.pub_diag.publish(self._diagnostics(None))
            return
        snap = self.trainer.snapshot()
        stacked = np.stack([snap.extrinsics[n] for n in self.names])
        now = time.monotonic()
        changed = self._published is None or not np.allclose(stacked, self._published, atol=1e-9)
        if changed or now - self._last_publish > 10.0:
            tfs = self._transforms(snap)
            for msg in tfs:
                self.pub_extrinsics.publish(msg)
            if self.pub_tf is not None:
                self.pub_tf.publish(TFMessage(transforms=tfs))
            self._published, self._last_publish = stacked, now
        self.pub_diag.publish(self._diagnostics(snap))
        self._overlay(now)

    def _overlay(self, now: float) -> None:
        """Publish a finished overlay, and ask the trainer thread for the next one when it is due."""
        job = self._overlay_job
        if job is not None:
            if not job.done():
                return
            self._overlay_job = None
            try:
                rgb = job.result()
            except Exception as exc:  # a picture is never worth stopping the node for; say why it is missing
                self.get_logger().warn(f'/sesc/overlay: {type(exc).__name__}: {exc}', throttle_duration_sec=30.0)
            else:
                msg = Image(height=rgb.shape[0], width=rgb.shape[1], encoding='rgb8', step=3 * rgb.shape[1],
                            data=rgb.tobytes())
                msg.header.stamp = self.get_clock().now().to_msg()
                msg.header.frame_id = self.frame[self.reference]
                self.pub_overlay.publish(msg)
                self.overlays_published += 1
        rate = self.cfg.node.overlay_rate_hz
        if (rate <= 0 or not self.overlay_pairs or not len(self.buffer)
                or now - self._last_overlay < 1.0 / rate or self.pub_overlay.get_subscription_count() == 0):
            return
        trainer, sample = self.trainer, self.buffer[-1]  # the latest sample: what the rig sees now
        self._last_overlay = now
        self._overlay_job = self.thread.call(lambda: render_overlay(
            trainer.model, sample, trainer.snapshot().extrinsics, self.names, self.overlay_pairs, trainer.device))

    def _diagnostics(self, snap) -> DiagnosticArray:
        out = trainer_diagnostics(self, snap)
        out.header.stamp = self.get_clock().now().to_msg()
        return out

    # ---- services ---------------------------------------------------------------------------
    def _on_save(self, request, response):
        if self.trainer is None:
            response.success, response.message = False, f'waiting for the rig on {self.cfg.tf_topic}; nothing to save'
            return response
        try:
            snap = self.trainer.snapshot()
            data = {'source': 'live', 'ingest': self.pipeline.stats.as_dict(), 'samples_buffered': len(self.buffer),
                    'samples_seen': snap.samples_seen, 'steps': snap.global_step}
            write_results(self.cfg.node.save_dir, snap, self.cfg.cameras, self.reference, self.prior, data,
                          log=self.trainer.log_rows(), stage_names=[s.name for s in self.trainer.stages],
                          camera_info={n: p.intr for n, p in self.preparers.items()})
            # the checkpoint is taken on the trainer thread between two steps (never mid-update)
            self.thread.call(self.trainer.save_checkpoint).result(timeout=120)
            response.success, response.message = True, f'results written to {self.cfg.node.save_dir}'
        except Exception as exc:
            response.success, response.message = False, f'{type(exc).__name__}: {exc}'
        return response

    def _on_reset(self, request, response):
        if self.trainer is None:
            response.success, response.message = False, f'waiting for the rig on {self.cfg.tf_topic}; not started'
            return response
        old = self.thread
        self.trainer = None  # diagnostics say "building the networks" until the new one runs

        def restart() -> None:  # stopping waits for the step in flight: never on the executor
            old.stop()
            self._first_start()

        threading.Thread(target=restart, name='sesc-trainer-restart', daemon=True).start()
        response.success, response.message = True, ('calibration restarting from the prior (buffered samples '
                                                     'kept); /diagnostics says when it trains')
        return response
