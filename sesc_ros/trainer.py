"""Steps the curriculum over rig samples; thread-safe snapshots; atomic checkpoints; exact resume."""

from __future__ import annotations

import collections
import concurrent.futures
import importlib
import math
import os
import queue
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import torch
from torch import Tensor

from .config import Config, resolve_data_path
from .curriculum import Stage, build_curriculum
from .geometry import make_transform
from .losses.pose_consistency import eliminate_translation, pose_consistency_loss, rotation_fit, yaw_gain
from .model import SescModel
from .networks import select_device
from .rig import LearnableRig
from .sample import Sample, collate
from .transforms import rotation_angle_deg

TURNING_YAW_RATE = 0.05  # rad/s: a sample counts as turning above this
MAX_MOTION_SAMPLES = 4096  # stage 2 optimises over at most this many samples' ego-motion
MAX_LOG_ROWS = 20_000
MIN_EGO_ROTATION_DEG = 0.1  # stage-2 guard: RMS ego-rotation per frame below which roll is undetermined
BLIND_POSE_NET_RATIO = 0.5  # stage-2 guard: pose net follows less than this share of the odometry's yaw
MAX_DIRECTION_RES_DEG = 20.0  # stage-2 guard: direction-of-travel residual that no rigid rig leaves
POSE_BIAS_LR_FACTOR = 10.0  # the per-camera pose bias (a few parameters) learns faster than the nets


@dataclass
class Quality:
    """Signals next to the estimate, so that "converged" can be checked, not just believed."""

    rot_change_deg: dict[str, float] = field(default_factory=dict)   # over the last window
    trans_change_m: dict[str, float] = field(default_factory=dict)
    rot_spread_deg: dict[str, float] = field(default_factory=dict)   # std over the window
    trans_spread_m: dict[str, float] = field(default_factory=dict)
    loss_trend: float = 0.0        # relative change of the loss per window (negative: improving)
    mean_speed: float = 0.0        # m/s over the samples of the window
    turning_fraction: float = 0.0  # share of samples with |yaw rate| > TURNING_YAW_RATE
    converged: bool = False
    reason: str = 'not started'
    rotation_fit: dict[str, dict] = field(default_factory=dict)  # stage 2's guard verdict per camera


@dataclass
class Snapshot:
    stage: str
    stage_index: int
    stage_step: int
    global_step: int
    finished: bool
    extrinsics: dict[str, np.ndarray]
    losses: dict[str, float]
    quality: Quality
    step_time_s: float = 0.0
    samples_seen: int = 0
    error: str | None = None
    intrinsics: dict[str, dict[str, float]] = field(default_factory=dict)  # SESC(I) corrections, when learned
    sequence_extrinsics: list[dict[str, np.ndarray]] = field(default_factory=list)  # per-sequence residual rigs


def _signed_yaw(s: Sample, ref: int) -> tuple[float, float]:
    """Yaw turned from frame t to t-1 and to t+1 [rad], from the odometry (0 when it gives none)."""
    # without a turn from ingest: |yaw rate| x the frame interval (distance / speed)
    turned = s.turn[ref] if s.turn is not None else abs(s.yaw_rate) * s.dist[ref] / max(abs(s.speed), 1e-3)
    sign = math.copysign(1.0, s.yaw_rate)
    return -sign * float(turned[0]), sign * float(turned[1])


class Trainer:
    def __init__(self, cfg: Config, names: list[str], source: Sequence[Sample],
                 prior: dict[str, np.ndarray] | None = None, checkpoint_dir: str | Path | None = None,
                 sequences: int = 1) -> None:
        """``sequences`` > 1 with train.sequence_residuals: samples carry a sequence index and each
        sequence gets its own small residual on the shared rig."""
        self.cfg = cfg
        torch.set_num_threads(cfg.train.threads)
        # torch.optim imports torch._dynamo on the first optimiser (about 2 s, holding the import
        # lock and the GIL): pay it here, before a live node's callbacks depend on the GIL
        importlib.import_module('torch._dynamo')
        self.device = select_device(cfg.train.device)
        backward = {c.name: c.backward for c in cfg.cameras}
        torch.manual_seed(cfg.train.seed)
        self.rig = LearnableRig(names, cfg.reference_name, backward, prior,
                                sequences if cfg.train.sequence_residuals else 1)
        self.model = SescModel(cfg, self.rig).to(self.device)
        self.model.init_pose_bias()
        self.stages: list[Stage] = build_curriculum(cfg.train)
        self.source = source
        self.checkpoint_dir = Path(checkpoint_dir) if checkpoint_dir else None
        self.stage_index, self.stage_step, self.global_step, self.samples_seen = 0, 0, 0, 0
        self.optimizer: torch.optim.Optimizer | None = None
        self.scheduler: torch.optim.lr_scheduler.LRScheduler | None = None
        self._motion: Tensor | None = None
        self._fit_start: Tensor | None = None  # rig rotations when stage 2 began (the guard's fallback)
        self._odometry_yaw: Tensor | None = None  # (M, 2) signed yaw turned to frames t-1 / t+1 (stage 2 samples)
        self.rotation_fit: dict[str, dict] = {}  # the stage-2 guard's verdict per camera
        self.history: collections.deque = collections.deque(maxlen=cfg.train.window + 1)
        self.loss_history: collections.deque = collections.deque(maxlen=cfg.train.window)
        self.motion_history: collections.deque = collections.deque(maxlen=cfg.train.window)
        # one row per step (stage, step, losses, extrinsics) for plots; bounded for the live node
        self.log: collections.deque[dict] = collections.deque(maxlen=MAX_LOG_ROWS)
        self._lock = threading.Lock()
        self._snapshot = self._make_snapshot({}, 0.0)
        if cfg.train.init_checkpoint:
            self.load_networks(resolve_data_path(cfg.train.init_checkpoint))

    # ---- stage handling -------------------------------------------------------------------------
    @property
    def finished(self) -> bool:
        return self.stage_index >= len(self.stages)

    @property
    def stage(self) -> Stage:
        return self.stages[min(self.stage_index, len(self.stages) - 1)]

    def _configure(self, stage: Stage) -> None:
        m = self.model
        m.rotation_from_odometry = self.cfg.train.rotation_from_odometry and not (
            stage.name == 'monodepth' and not self.cfg.train.init_checkpoint)
        for module, train in ((m.depth_net, stage.train_depth), (m.pose_net, stage.train_pose)):
            module.train(train)  # frozen: BatchNorm in eval mode, no optimiser
            for p in module.parameters():
                p.requires_grad_(train)
        m.pose_bias.requires_grad_(stage.train_pose)
        learn_K = self.cfg.train.learn_intrinsics and not stage.full_batch_motion  # SESC(I): every stage but 2
        m.intrinsics_delta.requires_grad_(learn_K)
        rig_params = [m.rig.euler] if stage.full_batch_motion else list(m.rig.parameters())
        if stage.full_batch_motion and self._fit_start is None:
            self._fit_start = m.rig.euler.detach().clone()
        for p in m.rig.parameters():
            p.requires_grad_(stage.train_extrinsics and any(p is q for q in rig_params))
        s = stage.settings
        groups = []
        if stage.train_depth:
            groups.append({'params': list(m.depth_net.parameters()), 'lr': s.lr_nets})
        if stage.train_pose:
            groups.append({'params': list(m.pose_net.parameters()), 'lr': s.lr_nets})
            groups.append({'params': [m.pose_bias], 'lr': s.lr_nets * POSE_BIAS_LR_FACTOR})
        if stage.train_extrinsics:
            groups.append({'params': rig_params, 'lr': s.lr_extrinsics})
        if learn_K:
            groups.append({'params': [m.intrinsics_delta], 'lr': self.cfg.train.lr_intrinsics})
        self.optimizer = (torch.optim.SGD(groups) if stage.optimizer == 'sgd' else torch.optim.Adam(groups))
        self.scheduler = None
        if stage.schedule == 'cosine':
            self.scheduler = torch.optim.lr_scheduler.CosineAnnealingLR(
                self.optimizer, max(s.steps, 1), eta_min=min(g['lr'] for g in groups) * 1e-3)

    def _motion_cache(self) -> Tensor:
        """Ego-motion of every sample (up to MAX_MOTION_SAMPLES) from the frozen pose net, float64."""
        if self._motion is None:
            n = len(self.source)
            idx = np.arange(n)
            if n > MAX_MOTION_SAMPLES:
                idx = np.sort(np.random.default_rng(self.cfg.train.seed).choice(n, MAX_MOTION_SAMPLES, replace=False))
            chunks = []
            self.model.pose_net.eval()
            ref = self.model.ref_index
            with torch.no_grad():
                yaw = []
                for a in range(0, len(idx), 8):
                    samples = [self.source[int(i)] for i in idx[a:a + 8]]
                    chunks.append(self.model.predict_poses(collate(samples, self.device)).double())
                    self.motion_history.extend((s.speed, s.yaw_rate) for s in samples)
                    yaw += [_signed_yaw(s, ref) for s in samples]
            self._motion = torch.cat(chunks)
            self._odometry_yaw = torch.tensor(yaw, dtype=torch.float64)
        return self._motion

    def _motion_loss(self) -> tuple[Tensor, dict[str, Tensor]]:
        P = self._motion_cache()
        rig, ref = self.model.rig, self.model.ref_index
        R = rig.rotations()
        t = eliminate_translation(R, P, ref, rig.translations().detach())
        tc = self.cfg.train
        return pose_consistency_loss(make_transform(R, t), P, ref, tc.pose_rot_weight, tc.pose_trans_weight)

    def _guard_rotation_fit(self) -> None:
        """End of stage 2: keep the starting rotations where the ego-motion cannot determine them.

        The fit always lowers the loss, even on an untrained pose net (seen: a stereo rig went
        1.8 -> 14.6 deg after 5 stage-1 steps; its ego-motion barely rotates, so roll about the
        direction of travel is free). All cameras keep their start when the reference's
        ego-rotation follows less than half of the odometry's turning with one consistent axis
        (``yaw_gain``: the net is blind to turning, or has the odometry's angle but not the axis) or
        is below MIN_EGO_ROTATION_DEG per frame (nothing determines roll); a camera keeps its start when
        its direction of travel misses the reference's by more than any rigid rig allows.
        """
        rig, ref = self.model.rig, self.model.ref_index
        P = self._motion_cache()
        with torch.no_grad():
            rot_res, dir_res, magnitude = rotation_fit(rig.rotations(), P, ref)
        seen = math.degrees(float(magnitude))
        yaw = self._odometry_yaw
        expected = math.degrees(float(yaw.square().mean().sqrt())) if yaw is not None else None
        gain = yaw_gain(P[:, ref, :, :3, :3], yaw) if expected is not None and expected > 0 else None
        if expected is not None and expected >= MIN_EGO_ROTATION_DEG and gain < BLIND_POSE_NET_RATIO:
            rig_reason = (f'pose net follows {gain:.2f} of the odometry\'s {expected:.3f} deg/frame of turning: '
                          'not trained enough')
        elif seen < MIN_EGO_ROTATION_DEG:
            rig_reason = f'{seen:.3f} deg/frame of ego-rotation: too little turning to determine roll'
        else:
            rig_reason = ''
        for i, name in enumerate(rig.others):
            k = rig.names.index(name)
            direction = math.degrees(float(dir_res[k]))
            reason = rig_reason or (f'direction of travel {direction:.1f} deg off: fits no rigid rig'
                                    if direction > MAX_DIRECTION_RES_DEG else '')
            kept = bool(self.cfg.train.stage2_guard and reason and self._fit_start is not None)
            if kept:
                with torch.no_grad():
                    rig.euler[i] = self._fit_start[i]
            self.rotation_fit[name] = {'rotation_residual_deg': round(math.degrees(float(rot_res[k])), 4),
                                       'rotation_residual_ratio': round(float(rot_res[k] / magnitude.clamp_min(1e-12)),
                                                                        4),
                                       'direction_residual_deg': round(direction, 3),
                                       'ego_rotation_deg': round(seen, 4),
                                       'odometry_rotation_deg': round(expected, 4) if expected is not None else None,
                                       'yaw_gain': round(gain, 4) if gain is not None else None,
                                       'kept_start': kept, 'reason': reason or 'ego-motion consistent'}

    def _advance(self) -> None:
        if self.stage.full_batch_motion:
            self._guard_rotation_fit()
        # Stage 2 keeps the rig's translations: the least-squares translations it optimises against
        # amplify ego-motion errors by 1 / (rotation per frame) and are only a device for the rotations.
        self._motion = None
        self.stage_index += 1
        self.stage_step = 0
        self.optimizer = None
        if not self.finished:  # the last stage's window stays for the final quality signals
            self.history.clear()
            self.loss_history.clear()
        self.save_checkpoint()

    # ---- one step -------------------------------------------------------------------------------
    def step(self) -> dict[str, float]:
        """One optimisation step of the current stage; returns its losses."""
        if self.finished:
            raise RuntimeError('curriculum finished')
        if len(self.source) == 0:
            raise RuntimeError('no samples to train on')
        stage = self.stage
        if self.optimizer is None:
            self._configure(stage)
        t0 = time.perf_counter()
        tc = self.cfg.train
        torch.manual_seed(tc.seed * 1_000_003 + self.global_step)
        samples: list[Sample] = []
        if stage.full_batch_motion:
            pc, parts = self._motion_loss()
            terms = {'pose_consistency': pc.float(), **{k: v.float() for k, v in parts.items()}}
        else:
            rng = np.random.default_rng([tc.seed, self.global_step])
            picks = rng.integers(len(self.source), size=tc.batch_size)
            samples = [self.source[int(i)] for i in picks]
            batch = collate(samples, self.device)
            out = self.model(batch, with_depth=stage.needs_depth, grad_pose=stage.train_pose,
                             grad_depth=stage.train_depth)
            terms = self.model.losses(batch, out, stage.losses)
        # in the terms' own order: a set's order changes with the process's string hash seed
        loss = sum(v for k, v in terms.items() if k in stage.losses or k == 'sequence_residual')
        assert self.optimizer is not None
        self.optimizer.zero_grad(set_to_none=True)
        if isinstance(loss, torch.Tensor) and loss.requires_grad:
            loss.backward()
            params = [p for g in self.optimizer.param_groups for p in g['params']]
            torch.nn.utils.clip_grad_value_(params, tc.grad_clip)
            self.optimizer.step()
            if self.scheduler is not None:
                self.scheduler.step()
        losses = {k: float(v.detach()) for k, v in terms.items()}
        losses['total'] = float(loss.detach()) if isinstance(loss, torch.Tensor) else float(loss)
        if not all(math.isfinite(v) for v in losses.values()):
            raise FloatingPointError(f'non-finite loss in stage {stage.name}: {losses}')
        self.stage_step += 1
        self.global_step += 1
        self.samples_seen += len(samples)
        E = self.rig.as_numpy()
        self.history.append(E)
        self.loss_history.append(losses['total'])
        self.motion_history.extend((s.speed, s.yaw_rate) for s in samples)
        row = {'stage': stage.name, 'global_step': self.global_step, 'losses': losses,
               'extrinsics': {n: e.tolist() for n, e in E.items()}}
        with self._lock:
            self.log.append(row)
        dt = time.perf_counter() - t0
        done = self.stage_step >= stage.settings.steps or self._stage_converged(stage)
        with self._lock:
            self._snapshot = self._make_snapshot(losses, dt)
        if self.checkpoint_dir and tc.checkpoint_every and self.global_step % tc.checkpoint_every == 0:
            self.save_checkpoint()
        if done:
            self._advance()
            with self._lock:
                self._snapshot = self._make_snapshot(losses, dt)
        return losses

    def run(self, stop: threading.Event | None = None,
            on_step: Callable[[Snapshot], None] | None = None) -> Snapshot:
        """Run the remaining curriculum in the calling thread (stops early when ``stop`` is set)."""
        while not self.finished and not (stop and stop.is_set()):
            self.step()
            if on_step:
                on_step(self.snapshot())
        return self.snapshot()

    def continue_refining(self, steps: int) -> None:
        """After the curriculum: re-open the last stage for ``steps`` more steps (live refinement)."""
        if not self.finished:
            return
        last = self.stages[-1]
        self.stages[-1] = replace(last, settings=replace(last.settings, steps=steps))
        self.stage_index = len(self.stages) - 1
        self.stage_step = 0
        self.optimizer = None

    # ---- signals --------------------------------------------------------------------------------
    def _window_change(self) -> tuple[dict[str, float], dict[str, float]]:
        if len(self.history) < 2:
            return {}, {}
        a, b = self.history[0], self.history[-1]
        rot = {n: rotation_angle_deg(a[n][:3, :3], b[n][:3, :3]) for n in b}
        trans = {n: float(np.linalg.norm(a[n][:3, 3] - b[n][:3, 3])) for n in b}
        return rot, trans

    def _stage_converged(self, stage: Stage) -> bool:
        s = stage.settings
        if not (s.tol_deg or s.tol_m) or self.stage_step < max(s.min_steps, self.history.maxlen or 1):
            return False
        rot, trans = self._window_change()
        return (not s.tol_deg or max(rot.values()) < s.tol_deg) and (not s.tol_m or max(trans.values()) < s.tol_m)

    def quality(self) -> Quality:
        q = Quality()
        q.rot_change_deg, q.trans_change_m = self._window_change()
        if len(self.history) >= 2:
            last = self.history[-1]
            for n in last:
                rots = [rotation_angle_deg(h[n][:3, :3], last[n][:3, :3]) for h in self.history]
                q.rot_spread_deg[n] = float(np.sqrt(np.mean(np.square(rots))))
                q.trans_spread_m[n] = float(np.linalg.norm(np.std([h[n][:3, 3] for h in self.history], axis=0)))
        if len(self.loss_history) >= 4:
            y = np.asarray(self.loss_history)
            slope = np.polyfit(np.arange(len(y)), y, 1)[0]
            q.loss_trend = float(slope * len(y) / (abs(y.mean()) + 1e-12))
        if self.motion_history:
            m = np.asarray(self.motion_history)
            q.mean_speed = float(np.abs(m[:, 0]).mean())
            q.turning_fraction = float((np.abs(m[:, 1]) > TURNING_YAW_RATE).mean())
        q.rotation_fit = {n: dict(v) for n, v in self.rotation_fit.items()}
        q.converged, q.reason = self._convergence_verdict(q)
        return q

    def _convergence_verdict(self, q: Quality) -> tuple[bool, str]:
        if self.global_step == 0:
            return False, 'not started'
        if q.mean_speed < self.cfg.ingest.min_speed:
            return False, 'vehicle (nearly) stopped: no supervision'
        if q.turning_fraction < 0.1:
            return False, ('straight-line driving only: roll about the direction of travel and translation '
                           'are unobservable')
        if not self.finished:
            return False, f'curriculum running (stage {self.stage.name})'
        rot = max(q.rot_change_deg.values(), default=math.inf)
        trans = max(q.trans_change_m.values(), default=math.inf)
        if rot > 0.05 or trans > 0.01:
            return False, f'still moving: {rot:.3f} deg / {trans:.4f} m over the last window'
        return True, 'curriculum complete, parameters stable, motion sufficiently exciting'

    def _make_snapshot(self, losses: dict[str, float], dt: float) -> Snapshot:
        intrinsics = {}
        if self.cfg.train.learn_intrinsics:
            d = self.model.intrinsics_delta.detach().cpu().double().numpy()
            intrinsics = {n: {'fx_scale': float(np.exp(d[i, 0])), 'fy_scale': float(np.exp(d[i, 1])),
                              'cx_shift_of_width': float(d[i, 2]), 'cy_shift_of_height': float(d[i, 3])}
                          for i, n in enumerate(self.rig.names)}
        return Snapshot(self.stage.name if not self.finished else 'done', self.stage_index, self.stage_step,
                        self.global_step, self.finished, self.rig.as_numpy(), dict(losses), self.quality(),
                        dt, self.samples_seen, intrinsics=intrinsics,
                        sequence_extrinsics=self.rig.sequence_extrinsics())

    def log_rows(self) -> list[dict]:
        """A copy of the per-step log, safe while the trainer thread runs."""
        with self._lock:
            return list(self.log)

    def snapshot(self) -> Snapshot:
        with self._lock:
            return self._snapshot

    # ---- checkpoints ----------------------------------------------------------------------------
    def state_dict(self) -> dict:
        return {
            'format': 'sesc_checkpoint/1',
            'model': self.model.state_dict(),
            'optimizer': self.optimizer.state_dict() if self.optimizer is not None else {},
            'scheduler': self.scheduler.state_dict() if self.scheduler is not None else {},
            'progress': torch.tensor([self.stage_index, self.stage_step, self.global_step, self.samples_seen]),
            'stages': [s.name for s in self.stages],
            'history': [torch.from_numpy(np.stack([h[n] for n in self.rig.names])) for h in self.history],
            'loss_history': torch.tensor(list(self.loss_history), dtype=torch.float64),
            'motion_history': torch.tensor(list(self.motion_history), dtype=torch.float64).reshape(-1, 2),
            'fit_start': self._fit_start if self._fit_start is not None else torch.zeros(0),
            'rotation_fit': self.rotation_fit,
        }

    def save_checkpoint(self, path: str | Path | None = None) -> Path | None:
        """Atomic write: a crash mid-save never leaves a truncated checkpoint behind."""
        if path is None:
            if self.checkpoint_dir is None:
                return None
            path = self.checkpoint_dir / 'checkpoint.pt'
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(path.suffix + '.tmp')
        torch.save(self.state_dict(), tmp)
        os.replace(tmp, path)
        return path

    def load_checkpoint(self, path: str | Path) -> None:
        state = torch.load(path, map_location=self.device, weights_only=True)
        if state.get('format') != 'sesc_checkpoint/1':
            raise ValueError(f'{path}: not a sesc checkpoint')
        if state['stages'] != [s.name for s in self.stages]:
            raise ValueError(f'{path}: checkpoint stages {state["stages"]} differ from the configured curriculum')
        self.model.load_state_dict(state['model'])
        self.stage_index, self.stage_step, self.global_step, self.samples_seen = (int(v) for v in state['progress'])
        self.optimizer = None
        if not self.finished and state['optimizer']:
            self._configure(self.stage)
            assert self.optimizer is not None
            self.optimizer.load_state_dict(state['optimizer'])
            if self.scheduler is not None and state.get('scheduler'):
                self.scheduler.load_state_dict(state['scheduler'])
        self.history.clear()
        for h in state['history']:
            self.history.append({n: h[i].numpy() for i, n in enumerate(self.rig.names)})
        self.loss_history.clear()
        self.loss_history.extend(state['loss_history'].tolist())
        self.motion_history.clear()
        self.motion_history.extend(tuple(r) for r in state['motion_history'].tolist())
        self.rotation_fit = dict(state.get('rotation_fit', {}))
        fit_start = state.get('fit_start')
        self._fit_start = fit_start.to(self.device) if fit_start is not None and fit_start.numel() else None
        with self._lock:
            self._snapshot = self._make_snapshot({}, 0.0)

    def save_networks(self, path: str | Path) -> None:
        """Depth + pose weights only (e.g. a stage-1 checkpoint to ship for fast calibrations)."""
        state = {'format': 'sesc_networks/1', 'depth_net': self.model.depth_net.state_dict(),
                 'pose_net': self.model.pose_net.state_dict(), 'pose_bias': self.model.pose_bias.detach().clone(),
                 'cameras': list(self.rig.names)}
        path = Path(path)
        tmp = path.with_suffix(path.suffix + '.tmp')
        torch.save(state, tmp)
        os.replace(tmp, path)

    def load_networks(self, path: str | Path) -> None:
        state = torch.load(path, map_location=self.device, weights_only=True)
        if state.get('format') != 'sesc_networks/1':
            raise ValueError(f'{path}: not a sesc networks checkpoint')
        self.model.depth_net.load_state_dict(state['depth_net'])
        self.model.pose_net.load_state_dict(state['pose_net'])
        # per-camera pose biases carry over by camera name (a new camera starts from zero)
        with torch.no_grad():
            for i, name in enumerate(state.get('cameras', [])):
                if name in self.rig.names:
                    self.model.pose_bias[self.rig.names.index(name)] = state['pose_bias'][i]


class TrainerThread:
    """Runs a trainer in the background; exceptions are kept for diagnostics, never raised."""

    def __init__(self, trainer: Trainer, min_samples: int = 1, idle_s: float = 0.2, refine_steps: int = 0) -> None:
        self.trainer, self.min_samples, self.idle_s = trainer, min_samples, idle_s
        self.refine_steps = refine_steps  # > 0: keep refining in the last stage after the curriculum
        self.stop_event = threading.Event()
        self.error: str | None = None
        self._calls: queue.Queue[tuple[Callable[[], object], concurrent.futures.Future]] = queue.Queue()
        self._thread = threading.Thread(target=self._loop, name='sesc-trainer', daemon=True)

    def start(self) -> None:
        self._thread.start()

    def call(self, fn: Callable[[], object]) -> concurrent.futures.Future:
        """Run ``fn`` on the trainer thread between two steps (e.g. a checkpoint that must not see
        a half-applied optimiser step); the future holds its result or exception."""
        future: concurrent.futures.Future = concurrent.futures.Future()
        if not self._thread.is_alive():
            future.set_exception(RuntimeError('trainer thread is not running'))
            return future
        self._calls.put((fn, future))
        return future

    def _run_calls(self) -> None:
        while True:
            try:
                fn, future = self._calls.get_nowait()
            except queue.Empty:
                return
            try:
                future.set_result(fn())
            except Exception as exc:  # handed to the caller
                future.set_exception(exc)

    def _loop(self) -> None:
        while not self.stop_event.is_set():
            self._run_calls()
            if self.trainer.finished and self.refine_steps > 0:
                self.trainer.continue_refining(self.refine_steps)
            if self.trainer.finished or len(self.trainer.source) < self.min_samples:
                self.stop_event.wait(self.idle_s)
                continue
            try:
                self.trainer.step()
            except Exception as exc:  # reported on diagnostics; the node stays up
                self.error = f'{type(exc).__name__}: {exc}'
                self.stop_event.wait(self.idle_s * 10)

    def stop(self, timeout: float = 30.0) -> None:
        self.stop_event.set()
        if self._thread.is_alive():
            self._thread.join(timeout)
        self._run_calls()  # nothing waits forever on a call queued as the thread stopped

    @property
    def alive(self) -> bool:
        return self._thread.is_alive()
