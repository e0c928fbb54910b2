"""The one configuration type. YAML files, CLI ``--set key=value`` overrides and ROS parameters
all fill :class:`Config`; the defaults here are the only defaults (the CPU preset)."""

from __future__ import annotations

import dataclasses
import math
import os
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml


class ConfigError(ValueError):
    """A configuration value that cannot be used; the message names the field."""


@dataclass
class CameraConfig:
    name: str = ''
    image_topic: str = ''
    info_topic: str = ''
    frame_id: str = ''
    backward: bool = False                 # faces backwards: rotation starts at (pi, 0, pi)
    neighbors: list[str] = field(default_factory=list)  # cameras it overlaps with (spatial losses)
    mask: str = ''                         # image file, non-zero = usable pixel (e.g. the ego body masked out)
    position: list[float] = field(default_factory=list)  # [x, y, z] m in the odometry's frame (the URDF's
    #                                        mounting): the velocity scaling's lever arm; empty: /tf_static


@dataclass
class IngestConfig:
    sync_slop_ms: float = 15.0             # max header-stamp spread across cameras in one rig frame
    min_speed: float = 1.0                 # m/s; slower triplets are gated as "stopped/too slow"
    allow_reverse: bool = False            # reversing triplets are gated unless true
    velocity_tolerance_ms: float = 60.0    # velocity may end this long before / start after a triplet (held)
    max_gap_factor: float = 1.8            # a triplet's frame gap may exceed the median by this factor
    frame_stride: int = 1                  # use every n-th rig frame as t-1 / t / t+1 neighbours
    use_prior: bool = True                 # start from /tf_static (the bag's, or the live topic's)
    strict: bool = False                   # refuse a damaged bag (truncated, corrupt, stale metadata)
                                           # instead of calibrating from what it holds (--strict)
    prior_file: str = ''                   # start from this calibration.yaml / results folder instead
                                           # (e.g. the rig's last calibration; the live node's only prior)
    prior_sigma_deg: float = 2.0           # how far a prior's rotations may be off, 1 sigma per axis: stage 2
                                           # keeps the start where its ego-motion determines an axis less
                                           # well than this (a camera without a prior: 90 deg)
    max_buffer_mb: float = 512.0           # live node: sample-buffer ceiling
    buffer_policy: str = 'informative'     # live node, when full: informative (keep the turns) | fifo
    lever_arm: bool = True                 # scale each camera's translation by the distance it travels
                                           # (vehicle speed + turn x its /tf_static position in the
                                           # odometry's frame); false or no /tf_static: the vehicle's
    straight_start_turns: bool = False     # samples emitted before the odometry's first non-zero yaw rate
                                           # get the angle they turned once it turns (zero on a straight
                                           # start); off: they keep the pose net's angle, as a source that
                                           # never fills the yaw rate does (docs/benchmarks.md "Session 35":
                                           # measured on two bench drives, not adopted)


@dataclass
class ModelConfig:
    height: int = 96
    width: int = 160
    encoder_channels: list[int] = field(default_factory=lambda: [16, 24, 32, 48, 64])
    encoder_blocks: list[int] = field(default_factory=lambda: [1, 1, 1, 1])
    decoder_channels: list[int] = field(default_factory=lambda: [16, 16, 24, 32, 48])
    scales: int = 2
    min_depth: float = 0.5
    max_depth: float = 150.0
    init_depth: float = 8.0
    focal_ref: float = 120.0               # depth is scaled by fx / focal_ref (rigs mix focal lengths)


@dataclass
class StageConfig:
    """One curriculum stage; the table in curriculum.py gives the defaults."""

    name: str = ''
    steps: int = 0
    lr_nets: float = 0.0
    lr_extrinsics: float = 0.0
    lr_rotations: float = 0.0              # the cameras' rotations (radians) at their own rate; 0 = lr_extrinsics,
                                           # one rate for radians and metres
    schedule: str = ''                     # constant | cosine (decay to 1e-3 of the rates); '' = the table's
    min_steps: int = 0                     # converged-early check starts after this many steps
    tol_deg: float = 0.0                   # early stop when rotation change over the window is below
    tol_m: float = 0.0
    temporal_scales: int = 0               # the temporal term at the N finest decoder scales; 0 = the table's
                                           # (the finest in stage 4, every scale in stages 1 and 3)
    batch_size: int = 0                    # rig samples per step in this stage; 0 = train.batch_size
    spatial_frames: int = 0                # the spatial term's source frames: 1 = time t alone (no
                                           # spatio-temporal pairs, no pose net); 0 = t-1, t, t+1
    scale: str = ''                        # kept | free: whether the stage may change the rig's size
                                           # (RMS camera distance); '' = the table's (free everywhere)
    rotations: str = ''                    # held | free: whether the stage may turn the cameras (held:
                                           # translations alone); '' = the table's (free everywhere)
    resolution: int = 0                    # 2 / 4: the spatial term at that multiple of the training
                                           # resolution (frozen networks' depth resized; the polish
                                           # only); 0 = the training resolution
    average_nets: int = 0                  # the networks (a stage that trains them) end the stage as the mean
                                           # of their weights and BatchNorm statistics over its last N steps,
                                           # at most its second half (method/weight_average.py); 1: the last
                                           # step's; 0 = the table's (none)
    depth_scale: str = ''                  # camera | fixed: whether a stage with the depth net frozen learns
                                           # one depth scale per camera against the temporal term (the
                                           # velocity's metric scale); '' = the table's


STAGE2_KEEP_RULES = ('position', 'common', 'translation')  # train.stage2_keep (method/stage2_centres.py)


@dataclass
class TrainConfig:
    batch_size: int = 1                    # rig samples (each holds every camera) per step
    threads: int = 0                       # torch intra-op threads; 0 = auto: every core offline, all but one
                                           # in the live node (its callbacks keep a core)
    seed: int = 0
    device: str = 'auto'                   # auto | cpu | cuda[:n]
    grad_clip: float = 10.0
    spatial_weight: float = 0.1
    spatial_levels: int = 1                # >1: spatial loss also at 1/2, 1/4 ... resolution (coarse-to-fine)
    spatial_occlusion: float = 0.0         # >0: the spatial term leaves out pixels that a same-time
                                           # neighbour sees occluded (its own depth nearer by more than
                                           # this share of the pixel's); 0: off
    capture_times: bool = True             # the spatial term places each image at its own header stamp: a
                                           # neighbour captured milliseconds later has moved on by that part
                                           # of its ego-motion (method/capture_times.py); false: every image
                                           # of a rig frame at the reference's instant (the paper's)
    align_turns: str = 'net'               # net | road | '': the polish (pose net frozen) turns each camera about
                                           # one axis by the odometry's signed angle, the pose net keeping its
                                           # rotation's other components: the axis is the slope of the net's
                                           # rotations on the odometry's signed yaw (net) or the road's normal
                                           # from the trained depth (road); '': the net's own axis and sign
                                           # (method/turn_alignment.py)
    align_turns_rows: float = 0.3          # the bottom share of the rows that align_turns=road fits the road to
    automask: bool = True                  # the temporal term's monodepth2 auto-mask (a pixel whose unwarped
                                           # context matches better is left out); false: every pixel counts
    smooth_weight: float = 1e-3
    pose_rot_weight: float = 1.0
    pose_trans_weight: float = 1.0
    crop_top: float = 0.15                 # rows excluded from the spatial loss (top share, bottom share)
    crop_bottom: float = 0.0               # the reference release's 0.25 leaves out the near ground, which is
                                           # what tells a camera's turn from its shift (docs/benchmarks.md
                                           # "Session 33"); mask the ego body per camera (cameras.X.mask)
    checkpoint_every: int = 100
    stop_after_steps: int = 0              # sesc calibrate: stop after this many steps in all and write
                                           # that state (a time box; --resume goes on); 0: the curriculum
    skip_stages: list[str] = field(default_factory=list)
    stages: dict[str, StageConfig] = field(default_factory=dict)  # per-stage overrides by name
    init_checkpoint: str = ''              # networks from a checkpoint this project produced
    window: int = 50                       # steps for parameter-change / loss-trend signals
    max_bad_steps: int = 10                # non-finite / exploding steps in a row (each undone, rate
                                           # halved) before the run stops with what it had
    use_extrinsics: bool = True            # false: SESC-dagger ablation (no spatial / pose-consistency terms)
    learn_intrinsics: bool = False         # SESC(I): refine each camera's fx, fy, cx, cy (every stage but 2)
    lr_intrinsics: float = 1e-3            # Adam rate on (log fx, log fy, cx / W, cy / H) corrections
    drive_scale_max: int = 4               # several drives (sesc calibrate A B C): a stage-1 fine-tune that goes on
                                           # (finetune_min_yaw_gain) does so by one block per drive, and stage 3
                                           # runs its minimum once per drive, up to this many times one drive's;
                                           # 1: one drive's schedule
    sequence_residuals: bool = False       # one shared rig + a small residual per bag (sesc calibrate BAG BAG ...)
    sequence_residual_weight: float = 1e-3  # penalty per rad^2 / m^2 of residual
    rotation_from_odometry: bool = True    # set each camera's predicted rotation angle to the angle the odometry
                                           # turned between the frames (yaw; roll and pitch where given; the same
                                           # for every rigid camera); off, or no yaw rate: the paper's pose net.
                                           # Not in a stage 1 from scratch: with its angle fixed, a new net
                                           # cannot learn which way it turns (it keeps one axis for both)
    travel_lr_factor: float = 10.0         # stage 3's translation rate x this while a camera's translation start
                                           # is unknown (no prior, no cameras.<name>.position): Adam moves a
                                           # parameter about its rate per step, and 1e-3 does not travel metres
    hand_eye: bool = True                  # after stage 2, a translation no prior or position gives starts where
                                           # the cameras' tracked corners put it as the vehicle turns (hand-eye,
                                           # method/hand_eye.py): along the reference's axis of travel; the
                                           # sideways offset and the height stay at zero for stage 3 to find
    levers_from_estimate: bool = True      # the same cameras: after stage 2, each one's velocity scaling follows
                                           # its estimated position (the lever arm of the turns; the reference on
                                           # the vehicle's centre line) and the pose-consistency translation term
                                           # is on again; off: the vehicle's distance for all, that term off
    finetune_min_yaw_gain: float = 0.7     # stage 1 from train.init_checkpoint: the fine-tune goes on, one more
                                           # block of its length at a time, while the pose net follows less than
                                           # this share of the odometry's turning (a rig the networks never saw);
                                           # 0: never; an explicit train.stages.monodepth.steps is run as given
    finetune_max_steps: int = 900          # ... up to this many stage-1 steps in all
    uncertainty_samples: int = 32          # at the curriculum's end: each camera's per-axis standard deviation from
                                           # the photometric objective's gradients over this many samples (0: off)
    uncertainty_curvature_samples: int = 16  # ... and its curvature over this many (2 x (6 (N-1) + 1) evaluations)
    determined_std_deg: float = 1.0        # "converged" needs every camera's final rotation std below this per axis
    determined_std_m: float = 0.1          # ... and its position std below this per axis
    stage2_guard: bool = True              # stage 2 keeps the starting rotations when the pose net's ego-motion
                                           # cannot determine them (see method/rotation_stage.py)
    stage2_check: bool = True              # a camera with a prior goes back to its start where the overlap's
                                           # same-time spatial term is lower there than at stage 2's change
                                           # (method/stage2_check.py)
    rig_positions: str = 'translation'     # what stages 3 on move as a camera's position: translation (t of
                                           # T_cam<-ref, which a turn of the camera swings about the reference)
                                           # | centre (the camera centre in the reference frame, which a turn
                                           # leaves in place; method/rig.py)
    stage2_keep: str = 'common'            # where stage 2's new rotations leave a prior's camera centres (it
                                           # trains rotations alone): position (where the start put them) |
                                           # common (turned together by the cameras' mean correction, the
                                           # reference's own error) | translation (t of T_cam<-ref kept: each
                                           # centre swings by its correction, 5 cm per degree at 2.8 m)


@dataclass
class NodeConfig:
    """Live-node settings (ROS parameters under ``node.*``)."""

    publish_rate_hz: float = 1.0           # /sesc/extrinsics and /diagnostics timer
    publish_tf_static: bool = False        # also publish the rig on /tf_static (off: never fights a URDF)
    overlay_rate_hz: float = 0.5           # /sesc/overlay (only while someone subscribes; 0: never)
    input_qos: str = 'sensor_data'         # sensor_data (best effort) | reliable (e.g. for bags replayed reliably)
    stale_after_s: float = 2.0             # diagnostics go STALE when a camera is silent this long
    min_samples: int = 20                  # samples buffered before the trainer starts
    tf_wait_s: float = 5.0                 # wait this long for /tf_static to mount every camera before
                                           # training without it (0: don't wait); images wait too
    after_convergence: str = 'refine'      # refine (keep training at the last stage, the polish) | idle
    final_uncertainty: bool = False        # compute train.uncertainty_samples' final 1 sigma on the node too: it
                                           # holds the trainer thread (3 min on six cameras, 2 cores) at every end
    load_on_start: str = ''                # a checkpoint.pt to resume from
    save_dir: str = 'results/live'         # ~/save writes the results folder here
    gil_switch_ms: float = 0.5             # Python's thread switch interval: callbacks get the GIL promptly
                                           # while the trainer thread runs (Python's default 5 ms starves them)


@dataclass
class Config:
    cameras: list[CameraConfig] = field(default_factory=list)
    reference: str = ''                    # reference camera name (default: the first camera)
    odometry_topic: str = '/odom'
    odometry_type: str = 'nav_msgs/msg/Odometry'  # or geometry_msgs/msg/TwistStamped
    tf_topic: str = '/tf_static'
    ingest: IngestConfig = field(default_factory=IngestConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    node: NodeConfig = field(default_factory=NodeConfig)
    output_dir: str = 'results'

    @property
    def reference_name(self) -> str:
        return self.reference or (self.cameras[0].name if self.cameras else '')

    def validate(self) -> None:
        names = [c.name for c in self.cameras]
        if len(set(names)) != len(names):
            raise ConfigError(f'cameras: duplicate names {names}')
        if self.cameras and self.reference_name not in names:
            raise ConfigError(f'reference: {self.reference!r} is not one of {names}')
        for i, c in enumerate(self.cameras):
            for n in c.neighbors:
                if n not in names:
                    raise ConfigError(f'cameras[{i}].neighbors: unknown camera {n!r}')
            if c.position and len(c.position) != 3:
                raise ConfigError(f'cameras.{c.name}.position: [x, y, z] in metres, got {c.position}')
        for key in ('height', 'width'):
            v = getattr(self.model, key)
            if v < 64 or v % 32:
                raise ConfigError(f'model.{key}: must be a multiple of 32 and at least 64, got {v}')
        if self.odometry_type not in ('nav_msgs/msg/Odometry', 'geometry_msgs/msg/TwistStamped'):
            raise ConfigError(f'odometry_type: {self.odometry_type!r} is not Odometry or TwistStamped')
        if self.train.batch_size < 1:
            raise ConfigError('train.batch_size: must be >= 1')
        if self.train.threads < 0:
            raise ConfigError(f'train.threads: 0 (auto) or a positive count, got {self.train.threads}')
        if self.node.input_qos not in ('sensor_data', 'reliable'):
            raise ConfigError(f'node.input_qos: sensor_data or reliable, got {self.node.input_qos!r}')
        if self.node.after_convergence not in ('refine', 'idle'):
            raise ConfigError(f'node.after_convergence: refine or idle, got {self.node.after_convergence!r}')
        if self.train.align_turns not in ('', 'net', 'road'):
            raise ConfigError(f"train.align_turns: net, road or '' (off), got {self.train.align_turns!r}")
        if not 0.0 < self.train.align_turns_rows <= 1.0:
            raise ConfigError(f'train.align_turns_rows: a share of the rows in (0, 1], '
                              f'got {self.train.align_turns_rows}')
        if self.train.rig_positions not in ('translation', 'centre'):
            raise ConfigError(f'train.rig_positions: translation or centre, got {self.train.rig_positions!r}')
        if self.train.stage2_keep not in STAGE2_KEEP_RULES:
            raise ConfigError(f'train.stage2_keep: one of {", ".join(STAGE2_KEEP_RULES)}, '
                              f'got {self.train.stage2_keep!r}')
        if self.ingest.buffer_policy not in ('informative', 'fifo'):
            raise ConfigError(f'ingest.buffer_policy: informative or fifo, got {self.ingest.buffer_policy!r}')
        if self.node.publish_rate_hz <= 0:
            raise ConfigError('node.publish_rate_hz: must be positive')
        if self.ingest.prior_sigma_deg <= 0:
            raise ConfigError('ingest.prior_sigma_deg: must be positive')
        if not 0 < self.node.gil_switch_ms <= 100:
            raise ConfigError(f'node.gil_switch_ms: in (0, 100], got {self.node.gil_switch_ms}')
        for where, value in _numbers(self):
            if isinstance(value, float) and not math.isfinite(value):
                raise ConfigError(f'{where}: must be a finite number, got {value}')
            if value < 0 and not where.startswith('cameras['):  # positions may be negative
                raise ConfigError(f'{where}: must not be negative, got {value}')


def _numbers(obj: Any, prefix: str = '') -> list[tuple[str, float]]:
    """(dotted name, value) of every int / float field of a config tree (lists and dicts included)."""
    out: list[tuple[str, float]] = []
    if dataclasses.is_dataclass(obj):
        for f in dataclasses.fields(obj):
            out += _numbers(getattr(obj, f.name), f'{prefix}.{f.name}' if prefix else f.name)
    elif isinstance(obj, dict):
        for k, v in obj.items():
            out += _numbers(v, f'{prefix}.{k}')
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            out += _numbers(v, f'{prefix}[{i}]')
    elif isinstance(obj, int | float) and not isinstance(obj, bool):
        out.append((prefix, obj))
    return out


def available_cores() -> int:
    """Cores this process may run on (its CPU affinity, e.g. a container's or taskset's share)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def torch_threads(train: TrainConfig, reserve: int = 0) -> int:
    """train.threads, or with 0 (auto) every available core less ``reserve`` (at least one)."""
    return train.threads or max(1, available_cores() - reserve)


def resolve_data_path(path: str) -> Path:
    """A project file named relative to the checkout or the installed share (e.g. checkpoints/)."""
    p = Path(path).expanduser()
    if p.is_absolute() or p.exists():
        return p
    candidates = [Path(__file__).resolve().parents[1] / p]
    try:
        from ament_index_python.packages import get_package_share_directory

        candidates.insert(0, Path(get_package_share_directory('sesc_ros')) / p)
    except Exception:  # not in an ament prefix: the checkout is the only other place
        pass
    for c in candidates:
        if c.exists():
            return c
    raise ConfigError(f'{path}: not found (looked in {", ".join(str(c) for c in [p, *candidates])})')


def _coerce(value: Any, tp: Any, where: str) -> Any:
    origin = typing.get_origin(tp)
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise ConfigError(f'{where}: expected a mapping')
        return _fill(tp, value, where)
    if origin is list:
        (item,) = typing.get_args(tp)
        if not isinstance(value, list | tuple):
            raise ConfigError(f'{where}: expected a list')
        return [_coerce(v, item, f'{where}[{i}]') for i, v in enumerate(value)]
    if origin is dict:
        _, vt = typing.get_args(tp)
        if not isinstance(value, dict):
            raise ConfigError(f'{where}: expected a mapping')
        return {str(k): _coerce(v, vt, f'{where}.{k}') for k, v in value.items()}
    if origin in (typing.Union, types.UnionType):
        return value
    if value is None and tp is str:  # `key=` on the command line
        return ''
    try:
        if tp is bool:
            if isinstance(value, str):
                if value.lower() not in ('true', 'false', '1', '0', 'yes', 'no'):
                    raise ValueError(value)
                return value.lower() in ('true', '1', 'yes')
            return bool(value)
        if tp is int and isinstance(value, float) and not value.is_integer():
            raise ValueError(value)
        return tp(value)
    except (TypeError, ValueError):
        raise ConfigError(f'{where}: cannot read {value!r} as {tp.__name__}') from None


def _fill(cls: type, data: dict, prefix: str = '') -> Any:
    hints = typing.get_type_hints(cls)
    known = {f.name for f in dataclasses.fields(cls)}
    for key in data:
        if key not in known:
            where = f'{prefix}.{key}' if prefix else key
            raise ConfigError(f'{where}: unknown setting (known: {", ".join(sorted(known))})')
    kwargs = {k: _coerce(v, hints[k], f'{prefix + "." if prefix else ""}{k}') for k, v in data.items()}
    return cls(**kwargs)


def config_from_dict(data: dict) -> Config:
    cfg = _fill(Config, data or {})
    for c in cfg.cameras:
        c.frame_id = c.frame_id or f'cam_{c.name}'
    cfg.validate()
    return cfg


def to_dict(cfg: Config) -> dict:
    return dataclasses.asdict(cfg)


def apply_overrides(data: dict, overrides: list[str]) -> dict:
    """``key.sub=value`` strings (values parsed as YAML) merged into a nested dict."""
    for item in overrides:
        if '=' not in item:
            raise ConfigError(f'--set {item!r}: expected key=value')
        key, raw = item.split('=', 1)
        node = data
        parts = key.strip().split('.')
        for p in parts[:-1]:
            node = node.setdefault(p, {})
        node[parts[-1]] = yaml.safe_load(raw)
    return data


def load_config(path: str | Path | None = None, overrides: list[str] | None = None) -> Config:
    data: dict = {}
    if path:
        p = Path(path)
        if not p.exists():
            raise ConfigError(f'config: file {p} does not exist')
        try:
            data = yaml.safe_load(p.read_text()) or {}
        except yaml.YAMLError as exc:
            mark = getattr(exc, 'problem_mark', None)
            where = f'{p}:{mark.line + 1}:{mark.column + 1}' if mark else str(p)
            raise ConfigError(f'{where}: not valid YAML: {getattr(exc, "problem", None) or exc}') from None
        if not isinstance(data, dict):
            raise ConfigError(f'{p}: expected a mapping of settings, got {type(data).__name__}')
        if 'calibrator' in data and 'ros__parameters' in data['calibrator']:
            data = unflatten(data['calibrator']['ros__parameters'])
    return config_from_dict(apply_overrides(data, overrides or []))


def unflatten(params: dict) -> dict:
    """ROS parameter layout (dotted names, cameras as ``cameras.names`` + ``cameras.<name>.*``)."""
    out: dict = {}
    for key, value in params.items():
        node = out
        parts = key.split('.')
        for p in parts[:-1]:
            node = node.setdefault(p, {})
        node[parts[-1]] = value
    cams = out.get('cameras')
    if isinstance(cams, dict):
        names = cams.pop('names', list(cams))
        out['cameras'] = [{'name': n, **cams.get(n, {})} for n in names]
    return out
