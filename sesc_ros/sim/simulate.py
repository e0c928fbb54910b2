"""`sesc simulate`: render a drive of a rig into a rosbag2 MCAP bag plus ground truth."""

from __future__ import annotations

import math
import os
import shutil
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from rosbags.rosbag2 import StoragePlugin, Writer

from ..ingest import bag_messages as bm
from ..outputs.groundtruth import GroundTruth, GroundTruthCamera, write_ground_truth
from ..progress import progress_bar
from ..transforms import small_perturbation
from .render import Renderer
from .rigs import SimRig, load_rig
from .trajectory import KINDS, make_trajectory
from .world import build_world

START_NS = 1_700_000_000 * 1_000_000_000
BASE_FRAME = 'base_link'


@dataclass(frozen=True)
class SimConfig:
    rig: str = 'ddad6'              # preset name or rig YAML path
    width: int | None = None        # override the preset resolution
    height: int | None = None
    seconds: float = 20.0
    rate_hz: float = 10.0
    odom_rate_hz: float = 50.0
    trajectory: str = 'urban'
    seed: int = 0
    compressed: bool = True         # CompressedImage (jpeg) instead of raw Image
    jpeg_quality: int = 92
    gain_spread: float = 0.12       # per-camera exposure/gain in [1-x, 1+x]
    noise_std: float = 0.008        # pixel noise (fraction of full scale)
    stamp_jitter_ms: float = 1.0    # per-frame capture time offsets between cameras
    stamp_offset_ms: dict[str, float] = field(default_factory=dict)  # camera -> a constant capture delay
                                    # (cameras triggered one after another; stamped at capture)
    speed_noise_std: float = 0.02   # m/s
    speed_bias: float = 0.0         # m/s
    prior_noise_deg: float = 0.0    # perturbation of the /tf_static nominal rig
    prior_noise_m: float = 0.0
    focal_error: float = 0.0        # CameraInfo focal lengths off by a factor in [1-x, 1+x] per camera
                                    # (ground_truth.yaml keeps the true K): a case for SESC(I)
    parked_cars: bool = True
    depth: bool = False             # also save ground-truth depth maps
    workers: int = 0                # render processes (0: one per core, at most 2)
    storage: str = 'mcap'           # rosbag2 storage plugin: mcap | sqlite3

    def validate(self) -> None:
        checks = [
            (self.seconds > 0, f'seconds: duration must be positive, got {self.seconds}'),
            (self.rate_hz > 0, f'rate_hz: must be positive, got {self.rate_hz}'),
            (self.odom_rate_hz > 0, f'odom_rate_hz: must be positive, got {self.odom_rate_hz}'),
            (self.trajectory in KINDS, f'trajectory: unknown kind {self.trajectory!r} (known: {", ".join(KINDS)})'),
            (0 <= self.noise_std < 0.5, f'noise_std: must be in [0, 0.5), got {self.noise_std}'),
            (0 <= self.gain_spread < 0.9, f'gain_spread: must be in [0, 0.9), got {self.gain_spread}'),
            (self.stamp_jitter_ms >= 0, f'stamp_jitter_ms: must be >= 0, got {self.stamp_jitter_ms}'),
            (0 <= self.focal_error < 0.5, f'focal_error: must be in [0, 0.5), got {self.focal_error}'),
            (self.storage in ('mcap', 'sqlite3'), f'storage: must be mcap or sqlite3, got {self.storage!r}'),
        ]
        for ok, msg in checks:
            if not ok:
                raise ValueError(msg)


def camera_topics(name: str, compressed: bool) -> tuple[str, str]:
    base = f'/cameras/{name}'
    return (f'{base}/image_raw/compressed' if compressed else f'{base}/image_raw', f'{base}/camera_info')


# worker-process state for parallel rendering
_STATE: dict = {}


def _init_worker(cfg: SimConfig) -> None:
    traj = make_trajectory(cfg.trajectory, cfg.seconds + 1.0, cfg.seed)
    _STATE.update(cfg=cfg, rig=load_rig(cfg.rig, cfg.width, cfg.height), traj=traj,
                  renderer=Renderer(build_world(traj, cfg.seed, parked_cars=cfg.parked_cars)))


def _render_frame(job: tuple[int, np.ndarray, np.ndarray]) -> list[tuple[np.ndarray, np.ndarray]]:
    """Render all cameras of frame ``index`` at their capture times; returns uint8 RGB + depth."""
    index, times, gains = job
    cfg, rig, traj, renderer = _STATE['cfg'], _STATE['rig'], _STATE['traj'], _STATE['renderer']
    rng = np.random.default_rng((cfg.seed, index))
    out = []
    for cam, t, gain in zip(rig.cameras, times, gains, strict=True):
        rgb, depth = renderer.render(cam, traj.pose(t) @ cam.T_base_cam)
        rgb = rgb * gain * (1.0 + rng.normal(0, 0.01))
        if cfg.noise_std > 0:
            rgb = rgb + rng.normal(0, cfg.noise_std, rgb.shape)
        out.append(((np.clip(rgb, 0, 1) * 255 + 0.5).astype(np.uint8), depth))
    return out


def simulate(cfg: SimConfig, out: Path, progress: bool = True, overwrite: bool = False) -> Path:
    """Write the bag folder ``out`` (rosbag2, MCAP) with ground_truth.yaml and trajectory.csv inside."""
    cfg.validate()
    out = Path(out)
    rig: SimRig = load_rig(cfg.rig, cfg.width, cfg.height)
    if out.exists():
        if not overwrite:
            raise FileExistsError(f'out: {out} exists (pass --overwrite to replace it)')
        shutil.rmtree(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(cfg.seed + 101)
    n_frames = int(math.floor(cfg.seconds * cfg.rate_hz)) + 1
    frame_t = 0.2 + np.arange(n_frames) / cfg.rate_hz
    jitter = rng.uniform(-1, 1, (n_frames, len(rig.cameras))) * cfg.stamp_jitter_ms * 1e-3
    unknown = set(cfg.stamp_offset_ms) - {c.name for c in rig.cameras}
    if unknown:
        raise ValueError(f'stamp_offset_ms: no camera {", ".join(sorted(unknown))} in rig {rig.name}')
    delay = np.array([cfg.stamp_offset_ms.get(c.name, 0.0) for c in rig.cameras]) * 1e-3
    cam_times = frame_t[:, None] + jitter + delay[None]
    gains = 1.0 + rng.uniform(-cfg.gain_spread, cfg.gain_spread, len(rig.cameras))
    traj = make_trajectory(cfg.trajectory, cfg.seconds + 1.0, cfg.seed)

    plugin = StoragePlugin.MCAP if cfg.storage == 'mcap' else StoragePlugin.SQLITE3
    with Writer(out, version=9, storage_plugin=plugin) as writer:
        ts = bm.TYPESTORE
        img_type = 'sensor_msgs/msg/CompressedImage' if cfg.compressed else 'sensor_msgs/msg/Image'
        conns = {}
        for cam in rig.cameras:
            img_topic, info_topic = camera_topics(cam.name, cfg.compressed)
            conns[cam.name] = (writer.add_connection(img_topic, img_type, typestore=ts),
                               writer.add_connection(info_topic, 'sensor_msgs/msg/CameraInfo', typestore=ts))
        odom_conn = writer.add_connection('/odom', 'nav_msgs/msg/Odometry', typestore=ts)
        tf_conn = writer.add_connection('/tf_static', 'tf2_msgs/msg/TFMessage', typestore=ts,
                                        offered_qos_profiles=[bm.LATCHED_QOS])

        focal_rng = np.random.default_rng(cfg.seed + 303)
        reported_K = {}
        for cam in rig.cameras:  # what CameraInfo claims; the true K renders the images
            K = cam.K.copy()
            K[:2, :2] *= 1.0 + focal_rng.uniform(-cfg.focal_error, cfg.focal_error)
            reported_K[cam.name] = K
        prior_rng = np.random.default_rng(cfg.seed + 202)
        nominal = []
        for cam in rig.cameras:
            T = cam.T_base_cam
            if cfg.prior_noise_deg > 0 or cfg.prior_noise_m > 0:
                T = T @ small_perturbation(prior_rng, cfg.prior_noise_deg, cfg.prior_noise_m)
            nominal.append(bm.transform_stamped(T, START_NS, BASE_FRAME, cam.frame_id))
        writer.write(tf_conn, START_NS, ts.serialize_cdr(bm.tf_message(nominal), 'tf2_msgs/msg/TFMessage'))

        odom_t = np.arange(0.0, frame_t[-1] + 0.2, 1.0 / cfg.odom_rate_hz)
        speed, yaw_rate = traj.twist(odom_t)
        measured = speed + cfg.speed_bias + rng.normal(0, cfg.speed_noise_std, len(odom_t)) * (np.abs(speed) > 0.05)
        for t, v, w, T_ob in zip(odom_t, measured, yaw_rate, traj.pose(odom_t), strict=True):
            stamp = START_NS + int(round(t * 1e9))
            msg = bm.odometry_msg(stamp, T_ob, (float(v), 0.0, 0.0), (0.0, 0.0, float(w)))
            writer.write(odom_conn, stamp, ts.serialize_cdr(msg, 'nav_msgs/msg/Odometry'))

        depth_maps: dict[str, list[np.ndarray]] = {c.name: [] for c in rig.cameras}
        workers = cfg.workers or min(2, os.cpu_count() or 1)
        jobs = [(i, cam_times[i], gains) for i in range(n_frames)]
        bar = progress_bar(progress, total=n_frames, desc=f'render {rig.name} x{len(rig.cameras)}', unit='frame')
        if workers > 1:
            pool = ProcessPoolExecutor(workers, initializer=_init_worker, initargs=(cfg,))
            frames = pool.map(_render_frame, jobs, chunksize=2)
        else:
            pool = None
            _init_worker(cfg)
            frames = map(_render_frame, jobs)
        try:
            for i, rendered in enumerate(frames):
                for cam, (rgb, depth), t in zip(rig.cameras, rendered, cam_times[i], strict=True):
                    stamp = START_NS + int(round(t * 1e9))
                    img_conn, info_conn = conns[cam.name]
                    info = bm.camera_info_msg(reported_K[cam.name], cam.width, cam.height, stamp, cam.frame_id)
                    writer.write(info_conn, stamp, ts.serialize_cdr(info, 'sensor_msgs/msg/CameraInfo'))
                    if cfg.compressed:
                        msg = bm.compressed_image_msg(rgb, stamp, cam.frame_id, quality=cfg.jpeg_quality)
                    else:
                        msg = bm.image_msg(rgb, stamp, cam.frame_id)
                    writer.write(img_conn, stamp, ts.serialize_cdr(msg, img_type))
                    if cfg.depth:
                        depth_maps[cam.name].append(np.minimum(depth, 1000.0).astype(np.float16))
                bar.update(1)
        finally:
            bar.close()
            if pool is not None:
                pool.shutdown()

    E = rig.extrinsics()
    gt = GroundTruth(rig.reference, tuple(
        GroundTruthCamera(c.name, c.frame_id, E[c.name], c.T_base_cam, c.K, c.width, c.height)
        for c in rig.cameras))
    write_ground_truth(out / 'ground_truth.yaml', gt, {
        'base_frame': BASE_FRAME,
        'topics': {c.name: dict(zip(('image', 'camera_info'), camera_topics(c.name, cfg.compressed),
                                    strict=True)) for c in rig.cameras},
        'odometry_topic': '/odom',
        'simulation': {k: v for k, v in cfg.__dict__.items()},
    })
    ft = START_NS + np.round(frame_t * 1e9).astype(np.int64)
    poses = traj.pose(frame_t)
    sp, yr = traj.twist(frame_t)
    np.savetxt(out / 'trajectory.csv',
               np.column_stack([ft, poses[:, 0, 3], poses[:, 1, 3], np.arctan2(poses[:, 1, 0], poses[:, 0, 0]),
                                sp, yr]),
               delimiter=',', header='stamp_ns,x_m,y_m,yaw_rad,speed_mps,yaw_rate_radps '
                                     '(T_world<-base_link at the nominal frame time)',
               fmt=['%d', '%.6f', '%.6f', '%.9f', '%.6f', '%.9f'])
    if cfg.depth:
        np.savez_compressed(out / 'depth.npz', **{k: np.stack(v) for k, v in depth_maps.items()},
                            stamps_ns=np.round(START_NS + cam_times * 1e9).astype(np.int64))
    return out
