"""Reading recorded drives with rosbags (rosbag2 sqlite3/MCAP folders, bare .mcap, ROS 1 .bag) into
the shared ingest pipeline; camera discovery and the /tf_static prior."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ..config import CameraConfig, Config
from ..sample import Sample
from .bag_files import open_bag
from .bag_health import BagReader
from .decode import (
    DecodeError,
    ImagePreparer,
    Intrinsics,
    decode_camera_info,
    decode_velocity,
    odometry_frame,
    stamp_ns,
)
from .errors import BagError
from .pipeline import IngestPipeline, IngestStats
from .rig_prior import choose_levers
from .tf_tree import Edges, Mounting, add_transforms, camera_mounting

IMAGE_TYPES = ('sensor_msgs/msg/Image', 'sensor_msgs/msg/CompressedImage')
INFO_TYPE = 'sensor_msgs/msg/CameraInfo'
VELOCITY_TYPES = ('nav_msgs/msg/Odometry', 'geometry_msgs/msg/TwistStamped')
__all__ = ['BagError', 'open_bag']


def describe_topics(reader: BagReader) -> str:
    rows = sorted({(c.topic, c.msgtype, c.msgcount) for c in reader.connections})
    return '\n'.join(f'  {t}  [{m}]  {n} msgs' for t, m, n in rows)


def _namespace(topic: str) -> str:
    parts = topic.rstrip('/').split('/')
    while parts and parts[-1] in ('compressed', 'image_raw', 'image_rect', 'image_rect_color', 'image_color',
                                  'image', 'camera_info'):
        parts.pop()
    return '/'.join(parts)


def discover_cameras(reader: BagReader) -> list[CameraConfig]:
    """Image topics paired with a CameraInfo topic in the same namespace."""
    infos = {_namespace(c.topic): c.topic for c in reader.connections if c.msgtype == INFO_TYPE}
    cams, seen = [], set()
    for c in sorted(reader.connections, key=lambda c: c.topic):
        if c.msgtype in IMAGE_TYPES:
            ns = _namespace(c.topic)
            if ns in infos and ns not in seen:
                seen.add(ns)
                name = ns.strip('/').split('/')[-1] or 'camera'
                cams.append(CameraConfig(name=name, image_topic=c.topic, info_topic=infos[ns]))
    return cams


def read_tf_static(reader: BagReader, topic: str = '/tf_static') -> Edges:
    """child frame -> (parent frame, T_parent_child) from every /tf_static message."""
    conns = [c for c in reader.connections if c.topic == topic]
    edges: Edges = {}
    if not conns:  # (an empty connection list would make rosbags yield every message)
        return edges
    for conn, _, raw in reader.messages(connections=conns):
        add_transforms(edges, reader.deserialize(raw, conn.msgtype).transforms)
    return edges


@dataclass
class BagCameras:
    """Cameras resolved against a bag: topics, frame ids, intrinsics, and the mounting prior."""

    cameras: list[CameraConfig]
    reference: str
    T_base_cam: dict[str, np.ndarray] = field(default_factory=dict)  # from /tf_static, when present
    base_frame: str = ''
    camera_info: dict[str, Intrinsics] = field(default_factory=dict)  # filled by replay()
    levers: dict[str, np.ndarray] = field(default_factory=dict)  # camera positions in the odometry's frame
    lever_note: str = ''  # where the velocity scaling's per-camera distances come from (for reports)

    def prior_extrinsics(self) -> dict[str, np.ndarray] | None:
        if len(self.T_base_cam) != len(self.cameras):
            return None
        return Mounting(self.T_base_cam, self.base_frame).extrinsics(self.reference)


def _first_message(reader: BagReader, topic: str):
    """The first message on ``topic`` that deserializes (a corrupt one is counted later, in replay)."""
    conns = [c for c in reader.connections if c.topic == topic]
    if not conns:
        return None
    for conn, _, raw in reader.messages(connections=conns):
        try:
            return reader.deserialize(raw, conn.msgtype)
        except Exception:  # rosbags' serde raises several error types on corrupt bytes
            continue
    return None


def resolve_cameras(reader: BagReader, cfg: Config) -> BagCameras:
    """Configured cameras checked against the bag (or discovered), with frame ids and prior."""
    topics = {c.topic: c.msgtype for c in reader.connections}
    cams = [CameraConfig(**c.__dict__) for c in cfg.cameras] if cfg.cameras else discover_cameras(reader)
    if not cams:
        raise BagError('bag: no camera (Image/CompressedImage + CameraInfo) topics found; the bag holds:\n'
                       + describe_topics(reader))
    for c in cams:
        for what, topic in (('image_topic', c.image_topic), ('info_topic', c.info_topic)):
            if topic not in topics:
                raise BagError(f'cameras.{c.name}.{what}: topic {topic!r} is not in the bag; the bag holds:\n'
                               + describe_topics(reader))
        if not c.frame_id or c.frame_id == f'cam_{c.name}':
            first = _first_message(reader, c.info_topic)
            if first is not None and first.header.frame_id:
                c.frame_id = first.header.frame_id
    if cfg.odometry_topic not in topics:
        raise BagError(f'odometry_topic: {cfg.odometry_topic!r} is not in the bag; the bag holds:\n'
                       + describe_topics(reader))
    edges = read_tf_static(reader, cfg.tf_topic) if cfg.ingest.use_prior else {}
    mounting = camera_mounting(edges, {c.name: c.frame_id for c in cams})
    T_base = mounting.T_root_cam
    for c in cams:  # facing from the prior when it is known and not configured
        if c.name in T_base and not c.backward:
            c.backward = bool(T_base[c.name][0, 2] < 0.0)
    reference = cfg.reference or (cfg.cameras[0].name if cfg.cameras else _most_forward(cams, T_base))
    if reference not in [c.name for c in cams]:
        raise BagError(f'reference: {reference!r} is not one of {[c.name for c in cams]}')
    if not any(c.neighbors for c in cams):
        _auto_neighbors(reader, cams, T_base)
    levers, note = choose_levers(cfg, edges, mounting, odometry_frame(_first_message(reader, cfg.odometry_topic)))
    return BagCameras(cams, reference, T_base, mounting.root, levers=levers, lever_note=note)


def _most_forward(cams: list[CameraConfig], T_base: dict[str, np.ndarray]) -> str:
    if len(T_base) == len(cams):
        return max(cams, key=lambda c: T_base[c.name][0, 2]).name
    return cams[0].name


def _auto_neighbors(reader: BagReader, cams: list[CameraConfig], T_base: dict[str, np.ndarray]) -> None:
    """Cameras whose fields of view overlap (from the prior's optical axes and each camera's K)."""
    if len(T_base) != len(cams):
        for c in cams:  # no prior: assume every camera may overlap every other
            c.neighbors = [o.name for o in cams if o.name != c.name]
        return
    half_fov = {}
    for c in cams:
        info = _first_message(reader, c.info_topic)
        intr = decode_camera_info(info)
        half_fov[c.name] = math.atan2(intr.width / 2.0, intr.K[0, 0])
    for c in cams:
        z = T_base[c.name][:3, 2]
        c.neighbors = []
        for o in cams:
            if o.name == c.name:
                continue
            angle = math.acos(max(-1.0, min(1.0, float(z @ T_base[o.name][:3, 2]))))
            if angle < half_fov[c.name] + half_fov[o.name] - math.radians(5.0):
                c.neighbors.append(o.name)


def replay(reader: BagReader, cfg: Config, cams: BagCameras, sink: Callable[[Sample], None],
           progress: Callable[[int, int], None] | None = None, hires: int = 1) -> IngestStats:
    """Every message of the bag in log-time order through the shared ingest pipeline; ``hires``:
    the pipeline's second resolution (``method.curriculum.hires_factor``)."""
    names = [c.name for c in cams.cameras]
    pipeline = IngestPipeline(names, cams.reference, cfg.ingest, sink, levers=cams.levers, hires=hires)
    by_topic: dict[str, tuple[str, str]] = {}
    for c in cams.cameras:
        by_topic[c.image_topic] = ('image', c.name)
        by_topic[c.info_topic] = ('info', c.name)
    by_topic[cfg.odometry_topic] = ('velocity', '')
    preparers: dict[str, ImagePreparer] = {}
    for c in cams.cameras:  # a bag is random access: intrinsics are known before the first image
        info = _first_message(reader, c.info_topic)
        if info is not None:
            try:
                cams.camera_info[c.name] = decode_camera_info(info)
                preparers[c.name] = ImagePreparer(cams.camera_info[c.name], cfg.model.width, cfg.model.height,
                                                 hires)
            except DecodeError as exc:
                raise BagError(f'cameras.{c.name}.info_topic: {exc}') from None
            pipeline.set_intrinsics(c.name, preparers[c.name].K, preparers[c.name].hires)
    conns = [c for c in reader.connections if c.topic in by_topic]
    if not conns:
        raise BagError('bag: none of the configured topics are in the bag; it holds:\n' + describe_topics(reader))
    total = sum(c.msgcount for c in conns)
    done = 0
    try:
        for conn, _, raw in reader.messages(connections=conns):
            done += 1
            if progress and done % 50 == 0:
                progress(done, total)
            kind, name = by_topic[conn.topic]
            try:
                try:
                    msg = reader.deserialize(raw, conn.msgtype)
                except Exception as exc:  # a corrupt payload that the storage layer could not detect
                    if cfg.ingest.strict:
                        raise BagError(f'bag: message {done} on {conn.topic} does not deserialize and '
                                       f'--strict is set: {type(exc).__name__}: {exc}') from None
                    raise DecodeError(str(exc), 'corrupt_message') from None
                if kind == 'velocity':
                    if conn.msgtype not in VELOCITY_TYPES:
                        raise BagError(f'odometry_topic: {conn.topic} has type {conn.msgtype}, '
                                       f'expected one of {VELOCITY_TYPES}')
                    v, w, tilt = decode_velocity(msg, conn.msgtype)
                    pipeline.add_velocity(stamp_ns(msg), v, w, tilt)
                elif kind == 'info':
                    if name not in preparers:
                        intr = cams.camera_info[name] = decode_camera_info(msg)
                        preparers[name] = ImagePreparer(intr, cfg.model.width, cfg.model.height, hires)
                        pipeline.set_intrinsics(name, preparers[name].K, preparers[name].hires)
                else:
                    if name not in preparers:
                        pipeline.drop('no_camera_info')
                        continue
                    rgb = preparers[name].from_message(msg, conn.msgtype.endswith('CompressedImage'))
                    pipeline.add_image(name, stamp_ns(msg), rgb)
            except DecodeError as exc:
                pipeline.drop(exc.reason)
    except BagError:
        raise
    except Exception as exc:  # truncated / corrupt storage surfaces here
        raise BagError(f'bag: reading failed after {done} of {total} messages: {type(exc).__name__}: {exc}') from None
    pipeline.finish()
    if progress:
        progress(total, total)
    return pipeline.stats
