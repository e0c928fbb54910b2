"""Rig synchronisation and triplet assembly with motion gating and drop accounting.

Feed it decoded, resized images per camera (with header stamps) and velocities; it emits
:class:`~sesc_ros.sample.Sample` objects through ``sink``. No ROS or bag code here: the bag
replay and the live node both drive this same class.
"""

from __future__ import annotations

import bisect
import collections
import threading
import weakref
from collections.abc import Callable
from dataclasses import dataclass, field

import cv2
import numpy as np

from ..config import Config, IngestConfig
from ..sample import Sample

# reasons a frame or triplet is dropped (shown in reports and diagnostics)
DROP_REASONS = {
    'unmatched': 'camera image without partners within the sync slop',
    'out_of_order': 'stamp older than the last rig frame (out of order)',
    'duplicate': 'duplicate stamp',
    'stopped': 'vehicle stopped or slower than ingest.min_speed',
    'reversing': 'vehicle reversing (ingest.allow_reverse is false)',
    'gap': 'frames missing between t-1 and t+1',
    'no_odometry': 'no velocity covering the frame times',
    'bad_velocity': 'non-finite or implausible velocity message (over 150 m/s or 20 rad/s)',
    'decode': 'message could not be decoded',
    'corrupt_message': 'message bytes do not deserialize (a corrupt record in the bag)',
    'size_mismatch': 'image size differs from its camera_info',
    'no_camera_info': 'image before its camera_info',
}


@dataclass
class IngestStats:
    images: dict[str, int] = field(default_factory=lambda: collections.defaultdict(int))
    rig_frames: int = 0
    samples: int = 0
    velocities: int = 0
    dropped: dict[str, int] = field(default_factory=lambda: collections.defaultdict(int))
    clock_jumps: int = 0   # stamps that went back (a bag looped with use_sim_time): ingest restarted

    def as_dict(self) -> dict:
        return {'images': dict(self.images), 'rig_frames': self.rig_frames, 'samples': self.samples,
                'velocities': self.velocities, 'dropped': dict(self.dropped), 'clock_jumps': self.clock_jumps}


@dataclass
class _RigFrame:
    stamps: np.ndarray      # (N,) per camera header stamps
    images: list[np.ndarray]
    hires: list[np.ndarray] | None = None  # the same images at ``hires`` x the training resolution


def _reduced(image: np.ndarray, f: int) -> np.ndarray:
    """``image`` at 1 / ``f`` of its size (the exact f x f mean), or itself."""
    if f == 1:
        return image
    return cv2.resize(image, (image.shape[1] // f, image.shape[0] // f), interpolation=cv2.INTER_AREA)


def _triplet(prev: list[np.ndarray], cur: list[np.ndarray], nxt: list[np.ndarray]) -> np.ndarray:
    """(N, 3, H, W, 3) uint8: each camera's frames t-1, t, t+1, one copy of each image, no temporaries."""
    out = np.empty((len(cur), 3, *cur[0].shape), np.uint8)
    for i in range(len(cur)):
        out[i, 0], out[i, 1], out[i, 2] = prev[i], cur[i], nxt[i]
    return out


class VelocityBuffer:
    """Time-sorted (stamp, speed, angular rates) with interpolation, distance and turn integration."""

    def __init__(self, max_len: int = 100_000) -> None:
        self.t: list[int] = []
        self.v: list[float] = []
        self.w: list[float] = []
        self.wx: list[float] = []  # roll and pitch rates: zero unless the source gives them (IMU)
        self.wy: list[float] = []
        self.max_len = max_len
        self.gives_yaw_rate = False  # a source that never fills twist.angular reports exactly 0.0

    def add(self, stamp: int, v: float, w: float, tilt: tuple[float, float] = (0.0, 0.0)) -> None:
        i = bisect.bisect(self.t, stamp)
        if i > 0 and self.t[i - 1] == stamp:
            return
        for values, x in ((self.t, stamp), (self.v, v), (self.w, w), (self.wx, tilt[0]), (self.wy, tilt[1])):
            values.insert(i, x)
        self.gives_yaw_rate = self.gives_yaw_rate or w != 0.0
        if len(self.t) > self.max_len:
            del self.t[0], self.v[0], self.w[0], self.wx[0], self.wy[0]

    @property
    def latest(self) -> int:
        return self.t[-1] if self.t else -1

    def covers(self, a: int, b: int, tolerance: int = 0) -> bool:
        return bool(self.t) and self.t[0] <= a + tolerance and self.t[-1] >= b - tolerance

    def at(self, stamp: int) -> tuple[float, float]:
        """(speed, yaw rate) interpolated at ``stamp`` (held beyond the ends)."""
        w = self._window(stamp, stamp)
        return float(np.interp(stamp, self.t[w], self.v[w])), float(np.interp(stamp, self.t[w], self.w[w]))

    def _window(self, lo: int, hi: int) -> slice:
        """The samples interpolation over [lo, hi] needs: those inside and one beyond each end. Reading
        only these keeps a call independent of the buffer's length (a live node holds up to max_len)."""
        return slice(max(bisect.bisect_right(self.t, lo) - 1, 0), min(bisect.bisect_left(self.t, hi) + 1, len(self.t)))

    def integrals(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """(P, 5) integrals over each interval [a_p, b_p] (stamps, either order), in value x seconds,
        of |v|, v, roll rate, pitch rate and yaw rate: the trapezoid rule over the odometry samples
        with the values interpolated at the ends (held beyond the buffer's ends). One pass for all
        intervals: the cumulative integral at the samples plus the partial segment at each end."""
        lo, hi = np.minimum(a, b).astype(np.int64), np.maximum(a, b).astype(np.int64)
        w = self._window(int(lo.min()), int(hi.max()))
        t = np.asarray(self.t[w], float)
        v = np.asarray(self.v[w], float)
        f = np.stack([np.abs(v), v, np.asarray(self.wx[w], float), np.asarray(self.wy[w], float),
                      np.asarray(self.w[w], float)])                             # (5, M)
        cum = np.zeros_like(f)
        cum[:, 1:] = np.cumsum(0.5 * (f[:, 1:] + f[:, :-1]) * np.diff(t), axis=1)

        def at(x: np.ndarray) -> np.ndarray:  # (5, P) channel values at x; |v| of the interpolated v
            fx = np.stack([np.interp(x, t, row) for row in f[1:]])
            return np.concatenate([np.abs(fx[:1]), fx])

        lo_f, hi_f = lo.astype(float), hi.astype(float)
        f_lo, f_hi = at(lo_f), at(hi_f)
        first = np.searchsorted(t, lo_f, side='right')     # first sample strictly after lo
        last = np.searchsorted(t, hi_f, side='left') - 1    # last sample strictly before hi
        inside = first <= last
        i0, i1 = np.clip(first, 0, len(t) - 1), np.clip(last, 0, len(t) - 1)
        # lo -> first sample, the samples' own trapezoids, last sample -> hi (each end segment on
        # its own: |v| is not linear across a sign change, so no segment is split and re-joined)
        spans = (0.5 * (t[i0] - lo_f) * (f_lo + f[:, i0]) + (cum[:, i1] - cum[:, i0])
                 + 0.5 * (hi_f - t[i1]) * (f[:, i1] + f_hi))
        direct = 0.5 * (hi_f - lo_f) * (f_lo + f_hi)
        return (np.where(inside, spans, direct) * 1e-9).T

    def travel(self, a: np.ndarray, b: np.ndarray,
               levers: list[np.ndarray | None]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(metres travelled, radians turned, the vehicle's motion) over each interval [a_p, b_p].

        Distance: |v| integrated, or, with a lever (3,) for the interval, the distance a point
        mounted there in the odometry's frame (a camera) travels: the vehicle's displacement plus the
        turn's lever arm ``theta x lever``, to first order in the angle turned. Over a frame in which
        the vehicle turns 1 deg, a camera 0.85 m to its side travels 1.5 cm more or less than it does.
        Turn: |angular rates integrated| (small-angle: the rates of one frame interval commute),
        roll and pitch included where the source gives them. Motion (P, 4): the signed distance along
        the odometry frame's x and the turn vector, from which ``lever_distances`` gives the distance
        at any other lever arm (the trainer's, once it has estimated the positions)."""
        ints = self.integrals(a, b)
        theta = ints[:, 2:5]
        dist = ints[:, 0].copy()
        has = np.array([lv is not None for lv in levers])
        if has.any():
            L = np.stack([lv if lv is not None else np.zeros(3) for lv in levers])
            disp = np.cross(theta, L)
            disp[:, 0] += ints[:, 1]
            dist = np.where(has, np.linalg.norm(disp, axis=1), dist)
        return dist, np.linalg.norm(theta, axis=1), ints[:, 1:5].copy()


# how the velocity scaling's distances were chosen, for the ingest report and the node's log
OWN_DISTANCE = 'velocity scaling: each camera\'s own distance'
VEHICLE_DISTANCE = 'velocity scaling: the vehicle\'s distance for every camera'


def configured_levers(cfg: Config) -> dict[str, np.ndarray]:
    """cameras.<name>.position of every camera, when all of them give one and ingest.lever_arm is on
    (the live node's only source; a bag's /tf_static comes second)."""
    if not cfg.ingest.lever_arm or not cfg.cameras or not all(c.position for c in cfg.cameras):
        return {}
    return {c.name: np.asarray(c.position, float) for c in cfg.cameras}


CLOCK_JUMP_NS = 1_000_000_000  # a stamp this far behind the latest is a clock that jumped back, not jitter
MAX_WITHOUT_TURN = 10_000      # samples emitted before the odometry first turned, kept for their turn
MAX_PENDING = 64               # images per camera awaiting partners (a flood, or a silent reference camera)


class IngestPipeline:
    """Thread-safe: camera callbacks and the velocity callback may run on different threads."""

    def __init__(self, names: list[str], reference: str, cfg: IngestConfig,
                 sink: Callable[[Sample], None], intrinsics: dict[str, np.ndarray] | None = None,
                 levers: dict[str, np.ndarray] | None = None, hires: int = 1) -> None:
        """``levers``: each camera's position in the odometry's frame (from /tf_static), so that every
        camera's translation is scaled to the distance it travels itself; without them, the vehicle's.
        ``hires`` > 1: images arrive at that multiple of the training resolution
        (``ImagePreparer(..., hires)``), or at a camera's own smaller one (``set_intrinsics``); samples
        carry their frames at the training resolution and at the largest multiple every camera holds."""
        self.names, self.cfg, self.sink = list(names), cfg, sink
        self.hires = hires
        self.factor: dict[str, int] = {n: hires for n in self.names}  # each camera's images' multiple
        self.levers = [np.asarray(levers[n], float) if levers and n in levers else None for n in self.names]
        self.ref = self.names.index(reference)
        self.K: dict[str, np.ndarray] = dict(intrinsics or {})
        self.stats = IngestStats()
        self.velocity = VelocityBuffer()
        self._lock = threading.Lock()
        self._pending: dict[str, collections.OrderedDict[int, np.ndarray]] = {
            n: collections.OrderedDict() for n in self.names}
        self._frames: collections.deque[_RigFrame] = collections.deque(maxlen=2 * cfg.frame_stride + 1)
        self._waiting: collections.deque[tuple[_RigFrame, _RigFrame, _RigFrame]] = collections.deque()
        self._without_turn: collections.deque[weakref.ref[Sample]] = collections.deque(maxlen=MAX_WITHOUT_TURN)
        self._last_frame_stamp = -1
        self._last_used: dict[str, int] = {}  # per camera: stamp of its image in the latest rig frame
        self._gaps: collections.deque[int] = collections.deque(maxlen=50)
        self.slop_ns = int(cfg.sync_slop_ms * 1e6)
        self.tolerance_ns = int(cfg.velocity_tolerance_ms * 1e6)

    def set_intrinsics(self, name: str, K: np.ndarray, hires: int | None = None) -> None:
        """``K`` at the training resolution; ``hires``: the multiple of it the camera's images arrive at
        (its ``ImagePreparer.hires``; None: the pipeline's)."""
        with self._lock:
            self.K[name] = np.asarray(K, float)
            if hires is not None:
                self.factor[name] = min(hires, self.hires)

    def drop(self, reason: str, n: int = 1) -> None:
        with self._lock:
            self.stats.dropped[reason] += n

    # ---- inputs ---------------------------------------------------------------------------------
    def add_velocity(self, stamp: int, v: float, w: float, tilt: tuple[float, float] = (0.0, 0.0)) -> None:
        """Speed, yaw rate and (roll rate, pitch rate) in the vehicle frame at ``stamp``."""
        with self._lock:
            if not (np.isfinite(v) and np.isfinite(w) and np.isfinite(tilt).all()):
                self.stats.dropped['bad_velocity'] += 1
                return
            if self.velocity.t and stamp < self.velocity.latest - CLOCK_JUMP_NS:
                self._restart_time()
            self.velocity.add(stamp, v, w, tilt)
            self.stats.velocities += 1
            if self.velocity.gives_yaw_rate and self._without_turn:
                self._give_turns()
            self._flush_waiting(final=False)

    def add_image(self, name: str, stamp: int, rgb: np.ndarray) -> None:
        """``rgb``: already at the training resolution, times ``hires`` (see decode.ImagePreparer)."""
        with self._lock:
            self.stats.images[name] += 1
            if name not in self.K:
                self.stats.dropped['no_camera_info'] += 1
                return
            if stamp < max(self._last_frame_stamp, self._last_used.get(name, -1)) - CLOCK_JUMP_NS:
                self._restart_time()
            q = self._pending[name]
            last = self._last_used.get(name, -1)
            if stamp in q or stamp == last:
                self.stats.dropped['duplicate'] += 1
                return
            if stamp < last or stamp <= self._last_frame_stamp - self.slop_ns:
                self.stats.dropped['out_of_order'] += 1
                return
            q[stamp] = rgb
            while len(q) > MAX_PENDING:  # bounded however fast one camera publishes
                q.popitem(last=False)
                self.stats.dropped['unmatched'] += 1
            self._match()

    def finish(self) -> None:
        """End of input: resolve waiting triplets, count whatever is left unmatched."""
        with self._lock:
            self._flush_waiting(final=True)
            for q in self._pending.values():
                self.stats.dropped['unmatched'] += len(q)
                q.clear()

    # ---- internals (lock held) ------------------------------------------------------------------
    def _restart_time(self) -> None:
        """The clock went back: what is buffered belongs to the other timeline; start afresh (no
        triplet may span the jump, no negative interval reaches the velocity integration)."""
        self.stats.clock_jumps += 1
        for q in self._pending.values():
            self.stats.dropped['unmatched'] += len(q)
            q.clear()
        self.stats.dropped['no_odometry'] += len(self._waiting)
        self._waiting.clear()
        self._without_turn.clear()  # their stamps belong to the old timeline
        self._frames.clear()
        self._gaps.clear()
        self._last_frame_stamp = -1
        self._last_used = {}
        self.velocity = VelocityBuffer(self.velocity.max_len)

    def _match(self) -> None:
        ref_q = self._pending[self.names[self.ref]]
        while ref_q:
            t_ref = next(iter(ref_q))
            picks: dict[str, int] = {}
            for n in self.names:
                q = self._pending[n]
                # discard images too old to ever match this or a later reference stamp
                while q and next(iter(q)) < t_ref - self.slop_ns:
                    q.popitem(last=False)
                    self.stats.dropped['unmatched'] += 1
                best = min((s for s in q if abs(s - t_ref) <= self.slop_ns), key=lambda s: abs(s - t_ref),
                           default=None)
                if best is None:
                    # a partner may still arrive unless this camera is already past the window
                    if q and next(reversed(q)) > t_ref + self.slop_ns:
                        ref_q.popitem(last=False)
                        self.stats.dropped['unmatched'] += 1
                        break
                    return
                picks[n] = best
            else:
                frame = self._rig_frame(np.array([picks[n] for n in self.names], np.int64),
                                        [self._pending[n].pop(picks[n]) for n in self.names])
                self._last_used.update(picks)
                self._add_frame(frame)

    def _rig_frame(self, stamps: np.ndarray, images: list[np.ndarray]) -> _RigFrame:
        if self.hires == 1:
            return _RigFrame(stamps, images)
        factors = [self.factor[n] for n in self.names]
        # integer factors: INTER_AREA is the exact f x f mean, as the model's pooling
        small = [_reduced(im, f) for im, f in zip(images, factors, strict=True)]
        g = min(factors)  # the frame's second resolution: the largest that every camera holds
        hires = [_reduced(im, f // g) for im, f in zip(images, factors, strict=True)] if g > 1 else None
        return _RigFrame(stamps, small, hires)

    def _add_frame(self, frame: _RigFrame) -> None:
        t = int(frame.stamps[self.ref])
        if self._frames:
            self._gaps.append(t - int(self._frames[-1].stamps[self.ref]))
        self._last_frame_stamp = t
        self.stats.rig_frames += 1
        self._frames.append(frame)
        s = self.cfg.frame_stride
        if len(self._frames) == 2 * s + 1:
            self._waiting.append((self._frames[0], self._frames[s], self._frames[2 * s]))
            self._flush_waiting(final=False)

    def _flush_waiting(self, final: bool) -> None:
        while self._waiting:
            prev, cur, nxt = self._waiting[0]
            lo, hi = int(prev.stamps.min()), int(nxt.stamps.max())
            if not self.velocity.covers(lo, hi, self.tolerance_ns):
                if self.velocity.latest < hi and not final:
                    return  # wait for velocity to catch up
                self._waiting.popleft()
                self.stats.dropped['no_odometry'] += 1
                continue
            self._waiting.popleft()
            self._emit(prev, cur, nxt)

    def _emit(self, prev: _RigFrame, cur: _RigFrame, nxt: _RigFrame) -> None:
        t0 = int(cur.stamps[self.ref])
        v, w = self.velocity.at(t0)
        if self._gaps:
            median = float(np.median(self._gaps)) * self.cfg.frame_stride
            span = max(t0 - int(prev.stamps[self.ref]), int(nxt.stamps[self.ref]) - t0)
            if span > self.cfg.max_gap_factor * median:
                self.stats.dropped['gap'] += 1
                return
        if abs(v) < self.cfg.min_speed:
            self.stats.dropped['stopped'] += 1
            return
        if v < 0 and not self.cfg.allow_reverse:
            self.stats.dropped['reversing'] += 1
            return
        # camera i's [t-1, t] and [t, t+1] between its own stamps: rows i and N + i
        n = len(self.names)
        a = np.concatenate([prev.stamps, cur.stamps])
        b = np.concatenate([cur.stamps, nxt.stamps])
        dist, turned, motion = self.velocity.travel(a, b, self.levers * 2)
        dist = dist.reshape(2, n).T
        motion = motion.reshape(2, n, 4).transpose(1, 0, 2).astype(np.float32)
        turn = turned.reshape(2, n).T if self.velocity.gives_yaw_rate else None
        images = _triplet(prev.images, cur.images, nxt.images)
        K = np.stack([self.K[n] for n in self.names])
        hires = None
        if all(f.hires is not None for f in (prev, cur, nxt)):
            hires = _triplet(prev.hires, cur.hires, nxt.hires)
        self.stats.samples += 1
        stamps = np.stack([prev.stamps, cur.stamps, nxt.stamps], 1).astype(np.int64)
        sample = Sample(images, K, dist, t0, v, w, turn=turn, hires=hires, motion=motion, stamps=stamps)
        if turn is None and self.cfg.straight_start_turns:  # not turned yet: maybe a source that gives none
            self._without_turn.append(weakref.ref(sample))
        self.sink(sample)

    def _give_turns(self) -> None:
        """The odometry turned for the first time, so its yaw rates of exactly 0.0 so far were straight
        driving, not a source that fills none: the samples emitted before get the angle they turned
        (zero on a straight start) instead of leaving their rotation to the pose net."""
        n = len(self.names)
        while self._without_turn:
            sample = self._without_turn.popleft()()
            if sample is None or sample.turn is not None:
                continue  # dropped by the sink's buffer, or already given
            a = np.concatenate([sample.stamps[:, 0], sample.stamps[:, 1]])
            b = np.concatenate([sample.stamps[:, 1], sample.stamps[:, 2]])
            if self.velocity.covers(int(a.min()), int(b.max()), self.tolerance_ns):
                sample.turn = self.velocity.travel(a, b, self.levers * 2)[1].reshape(2, n).T
