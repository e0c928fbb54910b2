"""Steps the curriculum over rig samples: stage control, one optimisation step, thread-safe snapshots.

Stage 2's fit and guard live in rotation_stage.py, the convergence signals in convergence.py,
checkpoint files in checkpoints.py, the background thread in trainer_thread.py.
"""

from __future__ import annotations

import collections
import importlib
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np
import torch
from torch.profiler import record_function

from ..config import Config, resolve_data_path, torch_threads
from ..sample import Batch, Sample, collate
from . import checkpoints
from .convergence import ConvergenceMonitor, convergence_verdict
from .curriculum import FINETUNE_STEPS, HIRES_ROTATION_RATE, Stage, build_curriculum
from .distributed import DistContext
from .frozen_cache import FrozenNetCache
from .geometry import euler_to_matrix
from .hand_eye import fit_from_samples
from .lever_arms import levers_from_rig
from .losses.pose_consistency import turn_axis
from .model import Forward, SescModel
from .networks import select_device, use_channels_last
from .photometric_uncertainty import photometric_uncertainty
from .rig import LearnableRig
from .rig_layout import (
    MIN_TURN_RAD,
    OPTICAL_IN_BASE,
    configured_positions,
    reference_orientation,
    translations_from_positions,
)
from .rotation_stage import MIN_ODOMETRY_TURN_DEG, RotationStage
from .snapshot import Quality, Snapshot
from .stage2_centres import translations_after_rotation
from .stage2_check import FRACTIONS, check_corrections
from .step_guard import StepGuard
from .turn_alignment import estimate_for_model
from .weight_average import TailAverage

MAX_LOG_ROWS = 20_000
FINETUNE_MIN_GAIN_STEP = 0.03  # a stage-1 block that raised the yaw gain less than this ends the fine-tune
MAX_IDENTITY_MB = 192.0  # the identity errors of 250 samples of 6 cameras at 160 x 96
POSE_BIAS_LR_FACTOR = 10.0  # the per-camera pose bias (a few parameters) learns faster than the nets

__all__ = ['Quality', 'Snapshot', 'Trainer']


def _adam(groups: list[dict], device: torch.device) -> torch.optim.Adam:
    """Adam, as one fused kernel where torch has it: on CPU 2.2 against 14.2 ms a step over the
    networks' tensors (docs/benchmarks.md "Session 23"); it rounds differently from the per-tensor loop."""
    return torch.optim.Adam(groups, fused=device.type in ('cpu', 'cuda'))


class Trainer:
    def __init__(self, cfg: Config, names: list[str], source: Sequence[Sample],
                 prior: dict[str, np.ndarray] | None = None, checkpoint_dir: str | Path | None = None,
                 sequences: int = 1, reserve_cores: int = 0, dist: DistContext | None = None) -> None:
        """``sequences`` > 1 with train.sequence_residuals: samples carry a sequence index and each
        sequence gets its own small residual on the shared rig. ``reserve_cores``: cores that
        train.threads = 0 (auto) leaves to others (the live node's callbacks). ``dist``: this
        process's rank in a torchrun job; ``source`` is then this rank's share of the samples and
        the gradients of every trainable parameter are averaged over the ranks (DDP)."""
        self.cfg = cfg
        self.dist = dist or DistContext()
        torch.set_num_threads(torch_threads(cfg.train, reserve_cores))
        # torch.optim imports torch._dynamo on the first optimiser (about 2 s, holding the import
        # lock and the GIL): pay it here, before a live node's callbacks depend on the GIL
        importlib.import_module('torch._dynamo')
        self.device = select_device(cfg.train.device)
        if self.dist.enabled and self.device.type == 'cuda':  # one GPU per rank
            self.device = torch.device('cuda', torch.cuda.current_device())
        backward = {c.name: c.backward for c in cfg.cameras}
        torch.manual_seed(cfg.train.seed)
        self.rig = LearnableRig(names, cfg.reference_name, backward, prior,
                                sequences if cfg.train.sequence_residuals else 1)
        self.model = SescModel(cfg, self.rig).to(self.device)
        use_channels_last(self.device, self.model.depth_net, self.model.pose_net)
        self.model.init_pose_bias()
        no_prior = [n for n in self.rig.others if prior is None or n not in prior]
        # stage 4, polish (curriculum.py); stage 1's blocks and stage 3's minimum over this rank's drives
        self.drives = -(-max(sequences, 1) // self.dist.world_size)
        self.stages: list[Stage] = build_curriculum(cfg.train, prior=not no_prior, drives=self.drives)
        self.source = source
        self.checkpoint_dir = Path(checkpoint_dir) if checkpoint_dir else None
        self.stage_index, self.stage_step, self.global_step, self.samples_seen = 0, 0, 0, 0
        self.optimizer: torch.optim.Optimizer | None = None
        self.ddp: torch.nn.Module | None = None  # DistributedDataParallel over the model, per stage
        self.scheduler: torch.optim.lr_scheduler.LRScheduler | None = None
        # cameras whose translation the start does not know: stage 3 lets their translations travel
        # (train.travel_lr_factor), and the pose-consistency translation term is off in stages 3-4,
        # since without lever arms it asks for every camera to travel the vehicle's distance, which
        # holds only at zero offset (measured on the ddad6 drive from no prior: docs/benchmarks.md)
        # ... unless the user gave every camera's position (cameras.<name>.position): those start there
        self.positions = configured_positions(cfg)
        self.from_positions = no_prior if self.positions else []
        self.unplaced = [n for n in no_prior if n not in self.from_positions]
        self.hand_eye: dict[str, dict] = {}  # per camera placed by hand_eye.py after stage 2: its fit
        self.hand_eye_seconds = 0.0
        self.reference_in_base: np.ndarray | None = None  # R_{ref <- base} stage 2 measured (positions only)
        # R_{ref <- base} by which the unplaced cameras' velocity scaling follows their estimated positions
        # after stage 2 (train.levers_from_estimate, lever_arms.py); None: the ingested distances
        self.lever_frame: torch.Tensor | None = None
        if self.from_positions:
            self._place_from_positions(OPTICAL_IN_BASE)
        if self.unplaced:
            self.model.pose_trans_weight = 0.0
        self.turn_facts: dict[str, dict] = {}  # train.align_turns: the current stage's per-camera estimate
        self.stage2 = RotationStage({n: cfg.ingest.prior_sigma_deg for n in self.rig.others if n not in no_prior})
        self.frozen = FrozenNetCache()  # what the frozen nets give each sample
        self.per_image = FrozenNetCache(MAX_IDENTITY_MB)  # what a sample's images alone give (never cleared)
        self.rig_size = 0.0  # a stage that keeps the rig's scale holds it at this size (m); 0: free
        # the mean of the trained networks' weights over the stage's last train.stages.X.average_nets steps
        self.net_average: TailAverage | None = None
        self.monitor = ConvergenceMonitor(cfg.train.window)
        self.guard = StepGuard(cfg.train.max_bad_steps)  # non-finite / exploding steps undone and counted
        self.final_uncertainty: dict[str, dict] = {}  # the end's per-camera 1-sigma (photometric_uncertainty)
        self.uncertainty_seconds = 0.0  # what computing it took
        self.resolution = 1  # the current stage's spatial-term resolution (_carried_resolution)
        # told of work between steps that takes a while (the final uncertainty), for a progress display
        self.notify: Callable[[str], None] | None = None
        self.stage_ends: list[dict] = []  # one entry per finished stage: steps run and why it ended
        self.finetune_gains: list[float] = []  # the pose net's yaw gain after each stage-1 fine-tune block
        # one row per step (stage, step, losses, extrinsics) for plots; bounded for the live node
        self.log: collections.deque[dict] = collections.deque(maxlen=MAX_LOG_ROWS)
        self._lock = threading.Lock()
        self._overlapping = self.model.overlapping()  # cameras in a spatial pair: their rotation is constrained by it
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

    @property
    def rotation_fit(self) -> dict[str, dict]:
        """Stage 2's guard verdict per camera (empty before stage 2 ends)."""
        return self.stage2.verdict

    def configure_stage(self) -> None:
        """Freeze / unfreeze modules and build the optimiser of the current stage (paper Table I)."""
        stage, m = self.stage, self.model
        m.rotation_from_odometry = self.cfg.train.rotation_from_odometry and not (
            stage.name == 'monodepth' and not self.cfg.train.init_checkpoint)
        for module, train in ((m.depth_net, stage.train_depth), (m.pose_net, stage.train_pose)):
            module.train(train)  # frozen: BatchNorm in eval mode, no optimiser
            for p in module.parameters():
                p.requires_grad_(train)
        m.pose_bias.requires_grad_(stage.train_pose)
        self.resolution = self._carried_resolution(stage)
        self._align_turns(stage)
        m.scale_depth = stage.learn_depth_scale
        m.depth_log_scale.requires_grad_(stage.learn_depth_scale)
        learn_K = self.cfg.train.learn_intrinsics and not stage.full_batch_motion  # SESC(I): every stage but 2
        m.intrinsics_delta.requires_grad_(learn_K)
        # the photometric stages move the cameras' centres where train.rig_positions says so (rig.py)
        m.rig.use_centres(self.cfg.train.rig_positions == 'centre' and stage.refines_extrinsics)
        rig_params = [m.rig.euler] if stage.full_batch_motion else list(m.rig.parameters())

        def is_rotation(p: torch.Tensor) -> bool:
            return p is m.rig.euler or p is m.rig.seq_euler

        if stage.hold_rotations:
            rig_params = [p for p in rig_params if not is_rotation(p)]
        if stage.full_batch_motion and self.stage2.fit_start is None:
            self.stage2.fit_start = m.rig.euler.detach().clone()
        for p in m.rig.parameters():  # (an empty residual table of a single drive never trains)
            p.requires_grad_(stage.train_extrinsics and any(p is q for q in rig_params) and p.numel() > 0)
        s = stage.settings
        self.rig_size = m.rig.size() if stage.keep_scale and stage.train_extrinsics else 0.0  # 0: free
        trained = [net for net, on in ((m.depth_net, stage.train_depth), (m.pose_net, stage.train_pose)) if on]
        self.net_average = TailAverage(trained) if trained and s.average_nets > 0 else None
        groups = []
        if stage.train_depth:
            groups.append({'params': list(m.depth_net.parameters()), 'lr': s.lr_nets})
        if stage.train_pose:
            groups.append({'params': list(m.pose_net.parameters()), 'lr': s.lr_nets})
            groups.append({'params': [m.pose_bias], 'lr': s.lr_nets * POSE_BIAS_LR_FACTOR})
        if stage.train_extrinsics:
            travel = self.unplaced and self.cfg.train.travel_lr_factor != 1.0 and stage.name == 'extrinsics'
            if travel:
                rig_params = [p for p in rig_params if p is not m.rig.translation]
                groups.append({'params': [m.rig.translation], 'lr': s.lr_extrinsics * self.cfg.train.travel_lr_factor})
            lr_rotations = self._rotation_rate(stage)
            if lr_rotations > 0:  # radians at their own rate (a step of 3e-3 is 3 mm but 0.17 deg)
                rotations = [p for p in rig_params if is_rotation(p)]
                rig_params = [p for p in rig_params if not is_rotation(p)]
                if rotations:
                    groups.append({'params': rotations, 'lr': lr_rotations})
            if rig_params:
                groups.append({'params': rig_params, 'lr': s.lr_extrinsics})
        if stage.learn_depth_scale:
            groups.append({'params': [m.depth_log_scale], 'lr': s.lr_extrinsics})
        if learn_K:
            groups.append({'params': [m.intrinsics_delta], 'lr': self.cfg.train.lr_intrinsics})
        self.optimizer = torch.optim.SGD(groups) if stage.optimizer == 'sgd' else _adam(groups, self.device)
        self.scheduler = None
        self.ddp = None
        if self.dist.enabled and not stage.full_batch_motion:
            # rebuilt per stage: DDP reduces the parameters that require a gradient when it is built.
            # Stage 2 needs none: every rank fits the same gathered ego-motion.
            from torch.nn.parallel import DistributedDataParallel

            self.ddp = DistributedDataParallel(self.model, device_ids=[self.device.index] if self.device.type == 'cuda'
                                               else None, find_unused_parameters=False)
        if stage.schedule == 'cosine':
            self.scheduler = torch.optim.lr_scheduler.CosineAnnealingLR(
                self.optimizer, max(s.steps, 1), eta_min=min(g['lr'] for g in groups) * 1e-3)

    def _rotation_rate(self, stage: Stage) -> float:
        """The cameras' rotations' own rate in ``stage`` (0: the extrinsics' one): the config's
        lr_rotations, else, above the training resolution, a tenth of the extrinsics' (HIRES_ROTATION_RATE)."""
        s = stage.settings
        return s.lr_rotations or (s.lr_extrinsics * HIRES_ROTATION_RATE if self.resolution > 1 else 0.0)

    def _carried_resolution(self, stage: Stage) -> int:
        """``stage``'s spatial-term resolution (train.stages.<s>.resolution), at most the one every
        sample carries: ingest keeps no more than a camera's own images hold (ingest.decode.hires_within),
        so a bag recorded at the training resolution polishes at it, said once."""
        want = max(stage.settings.resolution, 1)
        if want == 1:
            return 1
        got = min((self.source[i].hires_factor for i in range(len(self.source))), default=want)
        if got < want and self.notify is not None:
            self.notify(f'{stage.name} at {got}x the training resolution, not {want}x: the samples hold no more '
                        '(a camera\'s own images are smaller than that)')
        return min(want, got)

    def _align_turns(self, stage: Stage) -> None:
        """train.align_turns: a stage with the pose net frozen (the polish) turns each camera about one axis
        by the odometry's signed angle, the axes estimated from those networks (method/turn_alignment.py).
        Not while the pose net trains: its axis moves, and the temporal term trains it on its own motion."""
        m = self.model
        m.turn_axes = None
        self.turn_facts = {}
        if not (self.cfg.train.align_turns and m.rotation_from_odometry and 'spatial' in stage.losses
                and not stage.train_pose):
            return
        found = estimate_for_model(m, self.source, self.device, self.cfg.train.align_turns,
                                   self.cfg.train.align_turns_rows,
                                   gather=self.dist.gather_rows if self.dist.enabled else None)
        if found is None:
            return
        axes, facts = found
        m.turn_axes = axes.to(self.device)
        self.turn_facts = {n: asdict(f) for n, f in zip(m.rig.names, facts, strict=True)}

    @staticmethod
    def _average_window(stage: Stage) -> int:
        """The stage's last steps whose networks are averaged: train.stages.X.average_nets, at most the
        stage's second half (a shortened stage averages what is past its middle, not its start)."""
        return min(stage.settings.average_nets, max(stage.settings.steps // 2, 1))

    def _extend_finetune(self, stage: Stage) -> bool:
        """At the end of a stage-1 fine-tune block: one more block while the pose net follows less
        than train.finetune_min_yaw_gain of the odometry's turning and still gains on it.

        Networks trained on one rig reach a rig they never saw slowly (ring4 in docs/benchmarks.md:
        0.50 of the turning after 150 steps, 0.70 after 600), and stage 2 can only fit rotations to
        ego-motion that follows the turns. The ego-motion computed here is stage 2's when no block
        follows (the networks do not change in between), so a rig that passes pays nothing.
        """
        tc, st2 = self.cfg.train, self.stage2
        st2.motion = None
        st2.motion_cache(self.model, self.source, tc.seed, self.device, self.monitor.record_motion,
                         gather=self.dist.gather_rows)
        gain, turning = st2.turning(self.model.ref_index)
        self.model.pose_net.train(stage.train_pose)
        if gain is None or turning < MIN_ODOMETRY_TURN_DEG:
            return False  # straight driving: the turning says nothing about the pose net
        self.finetune_gains.append(round(gain, 4))
        gained = len(self.finetune_gains) < 2 or gain - self.finetune_gains[-2] >= FINETUNE_MIN_GAIN_STEP
        if gain >= tc.finetune_min_yaw_gain or not gained:
            return False
        st2.motion = None  # the next block changes the pose net
        steps = min(stage.settings.steps + stage.extension_block, stage.extend_to)
        self.stages[self.stage_index] = replace(stage, settings=replace(stage.settings, steps=steps))
        return True

    def _stage_end(self, stage: Stage, converged: bool) -> dict:
        """Why and when a stage ended: its cap, or its convergence test before the cap."""
        rot, trans = self.monitor.drift()
        s = stage.settings
        if converged:
            reason = (f'converged early: mean pose moved {max(rot.values()):.4f} deg / {max(trans.values()):.5f} m '
                      f'between the last two windows of {self.cfg.train.window} steps, below tol '
                      f'{s.tol_deg or "-"} deg / {s.tol_m or "-"} m')
        else:
            reason = f'cap of {s.steps} steps reached'
        if stage.extend_to and self.finetune_gains:
            g = ', '.join(f'{v:.2f}' for v in self.finetune_gains)
            block = stage.extension_block
            blocks = f'{FINETUNE_STEPS}' + (f', then {block}' if block != FINETUNE_STEPS else '')
            reason += (f'; the pose net followed {g} of the odometry\'s turning after each block of '
                       f'{blocks} (goes on below {self.cfg.train.finetune_min_yaw_gain:g}, '
                       f'up to {stage.extend_to} steps, while it gains)')
        end = {'stage': stage.name, 'steps': self.stage_step, 'cap': s.steps, 'early': converged,
               'end_step': self.global_step, 'reason': reason}
        if stage.train_depth or stage.train_pose:
            end['lr_nets'] = s.lr_nets
        if stage.refines_extrinsics:
            end['scale'] = 'kept' if stage.keep_scale else 'free'  # stage 4 keeps it from a prior (curriculum.py)
            end['lr_extrinsics'] = s.lr_extrinsics  # the polish's is higher from a prior
            if lr_rotations := self._rotation_rate(stage):
                end['lr_rotations'] = lr_rotations
        if 'spatial' in stage.losses:
            end['resolution'] = self.resolution  # as it ran: no more than the samples hold (_carried_resolution)
        if stage.learn_depth_scale:
            end['depth_scale'] = {n: round(v, 5) for n, v in self.model.depth_scales().items()}
        if self.turn_facts:
            end['turn_alignment'] = self.turn_facts
        return end

    def translation_starts(self) -> dict:
        """Per non-reference camera where its translation started (for report.json), and the
        reference camera's orientation in the vehicle frame where stage 2 measured it."""
        out: dict = {n: 'cameras.<name>.position' if n in self.from_positions else
                     'hand-eye after stage 2 (from zero)' if n in self.hand_eye else
                     'zero (no prior, no position)' if n in self.unplaced else 'prior' for n in self.rig.others}
        if self.hand_eye:
            out['hand_eye'] = {**self.hand_eye, 'seconds': round(self.hand_eye_seconds, 2)}
        if self.reference_in_base is not None:
            out['reference_in_base'] = np.round(self.reference_in_base, 6).tolist()
        if self.lever_frame is not None:
            out['velocity_scaling'] = 'each camera\'s distance at its estimated position after stage 2'
        return out

    def start_note(self) -> str:
        """How the translations start, when no prior gives them (empty when one does), for the log."""
        if self.from_positions:
            return (f'translations of {", ".join(self.from_positions)} from cameras.<name>.position '
                    '(the reference camera\'s orientation measured after stage 2)')
        if self.unplaced:
            placing = ('; after stage 2 the turns place them along the direction of travel (hand-eye), the '
                       'sideways offset and height travel' if self.cfg.train.hand_eye else '')
            return (f'no prior and no cameras.<name>.position for {", ".join(self.unplaced)}: translations start at '
                    f'zero{placing} at {self.cfg.train.travel_lr_factor:g}x the rate in stage 3; half a metre '
                    'arrives, metres across small overlaps may not: give the positions (README)')
        return ''

    def _place_from_positions(self, R_ref_base: np.ndarray) -> None:
        """Translations of the cameras started from cameras.<name>.position: each camera's centre
        at its position, at the rig's current rotations (after stage 2 turned them, again)."""
        rig = self.rig
        with torch.no_grad():
            t = translations_from_positions(rig.rotations(), self.positions, rig.names, rig.reference, R_ref_base)
            for n in self.from_positions:
                rig.set_translations([rig.others.index(n)], t[rig.names.index(n)][None])

    def _place_by_hand_eye(self) -> None:
        """Translations no start gives, from how each camera moves as the vehicle turns (after
        stage 2, at its rotations; hand_eye.py). Directions the turns leave open stay at zero."""
        st2, rig, ref = self.stage2, self.rig, self.model.ref_index
        if st2.odometry_yaw is None or float(st2.odometry_yaw.square().sum().sqrt()) < MIN_TURN_RAD:
            return  # no odometry turn to read the rotations from (or none worth it)
        if self.notify is not None:
            self.notify('hand-eye: tracking corners to place the cameras without a translation start')
        axis = turn_axis(st2.motion[:, ref, :, :3, :3], st2.odometry_yaw).cpu().numpy()
        with torch.no_grad():
            R, t = (v.detach().double().cpu().numpy() for v in (rig.rotations(), rig.translations()))
        began = time.perf_counter()
        rows = [rig.names.index(n) for n in self.unplaced]
        fits = fit_from_samples(self.source, R, t, axis, ref, rows,
                                gather=self.dist.gather_rows if self.dist.enabled else None)
        for i, f in fits.items():
            n = rig.names[i]
            centre = f.centre(R[i])
            # the rig keeps stage 2's rotation; the fit's centre is what moves
            rig.set_translations([rig.others.index(n)], torch.from_numpy(-R[i] @ centre)[None])
            self.hand_eye[n] = {'centre_m': np.round(centre, 4).tolist(),
                                'centre_std_m': np.round(f.centre_std_m, 4).tolist(),
                                'held_directions': np.round(f.held.T, 3).tolist(), 'pairs': f.pairs}
        self.hand_eye_seconds = time.perf_counter() - began

    def _levers_follow_estimate(self) -> None:
        """From here on every camera's velocity scaling follows its estimated position, and the
        pose-consistency translation term, off while all cameras travelled the vehicle's distance, is
        on again. Needs the reference camera's orientation in the vehicle frame from stage 2's turns
        (without turns the lever arms change no distance, and nothing is changed) and samples that
        keep the vehicle's motion (``Sample.motion``, which every ingested sample has)."""
        st2 = self.stage2
        if st2.odometry_yaw is None or not len(self.source) or self.source[0].motion is None:
            return
        R = reference_orientation(st2.motion, st2.odometry_yaw, st2.odometry_sign, self.model.ref_index)
        if R is None:
            return
        self.follow_levers(R)
        if self.notify is not None:
            self.notify('velocity scaling: each camera\'s own distance at its estimated position from here on '
                        '(train.levers_from_estimate), with the pose-consistency translation term')

    def follow_levers(self, R_ref_base: np.ndarray) -> None:
        """Velocity scaling at the estimated positions with ``R_{ref <- base}`` (also on a resume)."""
        self.reference_in_base = R_ref_base
        self.lever_frame = torch.as_tensor(R_ref_base, dtype=torch.float64)
        self.model.pose_trans_weight = self.cfg.train.pose_trans_weight
        self._update_levers()

    def _update_levers(self) -> None:
        """The model's lever arms at the rig's current estimate (a step's start: they follow it)."""
        if self.lever_frame is None:
            return
        with torch.no_grad():
            L = levers_from_rig(self.rig.rotations(), self.rig.translations(), self.lever_frame)
        self.model.levers = L.float().to(self.device)

    def _centres_after_stage_2(self, names: list[str], rule: str) -> None:
        """After stage 2, which trains the rotations alone: the start's camera centres of ``names``
        placed at the new rotations by train.stage2_keep (stage2_centres.py)."""
        st2, rig = self.stage2, self.rig
        if st2.fit_start is None or not names:
            return
        rows = [rig.others.index(n) for n in names]
        fitted = [k for k, n in enumerate(names) if not st2.verdict.get(n, {}).get('kept_start')]
        with torch.no_grad():
            R_start = euler_to_matrix(st2.fit_start.to(rig.euler))[rows]
            t_now = rig.translations()[[rig.names.index(n) for n in names]]
            rig.set_translations(rows, translations_after_rotation(R_start, euler_to_matrix(rig.euler)[rows], t_now,
                                                                   rule, fitted))

    def _check_stage_2(self, start: torch.Tensor) -> None:
        """Each prior camera goes back to its start where the overlap's spatial term is lower there
        than at stage 2's change (stage2_check.py); the verdict records which it kept."""
        st2 = self.stage2
        cams = [n for n in st2.prior_sigma_deg if not st2.verdict.get(n, {}).get('kept_start')]
        check = check_corrections(self.model, self.source, self.device, start, cams,
                                  min_speed=self.cfg.ingest.min_speed,
                                  combine=self.dist.sum)
        if check is None:
            return
        for n, f in check.kept.items():
            v = st2.verdict[n]
            v['spatial_check'] = {'kept_fraction': f, 'spatial_loss_at': dict(zip(map(str, FRACTIONS), check.losses[n],
                                                                                 strict=True))}
            v['change_fit_kept_deg'] = {a: [fit, round(kept * f, 4)] for a, (fit, kept) in
                                        v['change_fit_kept_deg'].items()}
            if f < 1.0:
                at = check.losses[n]
                v['reason'] += (f'; start kept: the overlap\'s spatial term is lower there ({at[0]:.5f} '
                                f'against {at[-1]:.5f} at the fit)')

    def _advance(self) -> None:
        if self.stage.full_batch_motion:
            with torch.no_grad():  # stage 2 trains the rotations alone: its start is the start's rotations
                start = self.rig.stacked_at(self.stage2.fit_start.to(self.rig.euler), self.rig.translation) \
                    if self.stage2.fit_start is not None else None
            self.stage2.guard(self.model, self.cfg.train.stage2_guard)
            if self.from_positions and self.stage2.motion is not None:
                st2 = self.stage2
                self.reference_in_base = reference_orientation(st2.motion, st2.odometry_yaw, st2.odometry_sign,
                                                               self.model.ref_index)
                measured = self.reference_in_base
                self._place_from_positions(OPTICAL_IN_BASE if measured is None else measured)
            placed = [n for n in self.rig.others if n not in self.from_positions and n not in self.unplaced]
            self._centres_after_stage_2(placed, self.cfg.train.stage2_keep)
            if self.cfg.train.stage2_check and self.cfg.train.stage2_guard and start is not None:
                self._check_stage_2(start)
            if self.unplaced and self.cfg.train.hand_eye and self.stage2.motion is not None:
                self._place_by_hand_eye()
            if self.unplaced and self.cfg.train.levers_from_estimate and self.stage2.motion is not None:
                self._levers_follow_estimate()
            # Stage 2 never keeps its own translations: the least-squares translations it optimises
            # against amplify ego-motion errors by 1 / (rotation per frame) and are only a device for the
            # rotations. (A stage-1 fine-tune's last check leaves its ego-motion to stage 2.)
            self.stage2.motion = None
        self.frozen.clear()
        self.stage_index += 1
        self.stage_step = 0
        self.optimizer = None
        self.guard.stage_started()
        if not self.finished:  # the last stage's window stays for the final quality signals
            self.monitor.clear_window()
        else:
            self.final_uncertainty = self._final_uncertainty()
        self.save_checkpoint()

    def _final_uncertainty(self) -> dict[str, dict]:
        """Each camera's per-axis 1-sigma around the end, from the last stage's spatial term with the
        networks frozen (empty when off, or without overlapping cameras)."""
        tc = self.cfg.train
        if tc.uncertainty_samples <= 0 or not tc.use_extrinsics:
            return {}
        last = self.stages[-1].settings
        if self.notify is not None:
            self.notify(f'the final estimate\'s uncertainty: gradients of {tc.uncertainty_samples} samples, curvature '
                        f'of {tc.uncertainty_curvature_samples} (train.uncertainty_samples=0 leaves it out)')
        t0 = time.perf_counter()
        self._update_levers()
        # self.resolution: the last stage's, as it ran (set when it was configured)
        u = photometric_uncertainty(self.model, self.source, self.device, last.spatial_frames, self.resolution,
                                    tc.uncertainty_samples, tc.uncertainty_curvature_samples,
                                    self.cfg.ingest.min_speed)
        self.uncertainty_seconds = round(time.perf_counter() - t0, 1)
        return u.as_dict() if u is not None else {}

    # ---- one step -------------------------------------------------------------------------------
    def _stage_terms(self, stage: Stage) -> tuple[dict[str, torch.Tensor], list[Sample]]:
        """The current stage's loss terms: stage 2 over the cached ego-motion, others on a batch."""
        tc = self.cfg.train
        if stage.full_batch_motion:
            self.stage2.motion_cache(self.model, self.source, tc.seed, self.device, self.monitor.record_motion,
                                     gather=self.dist.gather_rows)
            pc, parts = self.stage2.loss(self.model, tc)
            return {'pose_consistency': pc.float(), **{k: v.float() for k, v in parts.items()}}, []
        # a retry after a bad step draws other samples (the same ones would fail the same way)
        retry = self.guard.faults.in_a_row
        rank = [1_000 + self.dist.rank] if self.dist.enabled else []  # each rank its own draws
        rng = np.random.default_rng([tc.seed, self.global_step] + ([retry] if retry else []) + rank)
        picks = rng.integers(len(self.source), size=stage.settings.batch_size or tc.batch_size)
        samples = [self.source[int(i)] for i in picks]
        self._update_levers()
        with record_function('collate'):
            batch = collate(samples, self.device, with_hires=self.resolution > 1)
        cached, cached_poses = self._cached_depth(stage), self._cached_poses(stage)
        forward = self.ddp if self.ddp is not None else self.model
        out = forward(batch, with_depth=stage.needs_depth and not cached, grad_pose=stage.train_pose,
                      grad_depth=stage.train_depth, with_poses=stage.needs_poses and not cached_poses)
        self._from_caches(stage, samples, batch, out)
        return self.model.losses(batch, out, stage.losses, stage.settings.temporal_scales,
                                 stage.settings.spatial_frames, self.resolution), samples

    def _cached_depth(self, stage: Stage) -> bool:
        """The stage's depth comes from the cache: the depth net is frozen (and so are the intrinsics)."""
        return stage.needs_depth and not stage.train_depth and not self.cfg.train.learn_intrinsics

    @staticmethod
    def _cached_poses(stage: Stage) -> bool:
        """The stage's ego-motion comes from the cache: the pose net is frozen (the polish)."""
        return stage.needs_poses and not stage.train_pose

    def _from_caches(self, stage: Stage, samples: list[Sample], batch: Batch, out: Forward) -> None:
        """Fill ``out`` with what the per-sample caches hold for the stage (computed on a miss)."""
        if self._cached_depth(stage):
            with record_function('forward.depth_net'):
                out.depth = self.frozen.depth(self.model, samples, batch)
        if self._cached_poses(stage):
            with record_function('forward.pose_net'):
                out.poses = self.frozen.poses(self.model, samples, batch)
        if 'temporal' in stage.losses:
            with record_function('loss.temporal'):
                out.identity = self.per_image.identity(samples, batch)

    def fill_caches(self) -> None:
        """Every sample's entries of the current stage's caches, as a long stage holds them once it
        has drawn every sample (``sesc bench step --warm``)."""
        for sample in self.source:
            self._from_caches(self.stage, [sample], collate([sample], self.device), Forward(None, None))

    def step(self) -> dict[str, float]:
        """One optimisation step of the current stage; returns its losses."""
        if self.finished:
            raise RuntimeError('curriculum finished')
        if len(self.source) == 0:
            raise RuntimeError('no samples to train on')
        stage = self.stage
        if self.optimizer is None:
            self.configure_stage()
        t0 = time.perf_counter()
        tc = self.cfg.train
        torch.manual_seed(tc.seed * 1_000_003 + self.global_step + 7919 * self.guard.faults.in_a_row)
        terms, samples = self._stage_terms(stage)
        # in the terms' own order: a set's order changes with the process's string hash seed
        loss = sum(v for k, v in terms.items() if k in stage.losses or k == 'sequence_residual')
        assert self.optimizer is not None
        self.optimizer.zero_grad(set_to_none=True)
        losses = {k: float(v.detach()) for k, v in terms.items()}
        losses['total'] = float(loss.detach()) if isinstance(loss, torch.Tensor) else float(loss)
        fault = self.guard.loss_fault(losses)
        if self.dist.any(bool(fault)) and not fault:  # every rank skips the step, or none
            fault = 'non-finite loss on another rank'
        if not fault and isinstance(loss, torch.Tensor) and loss.requires_grad:
            with record_function('backward'):
                loss.backward()
            with record_function('optimizer'):
                params = [p for g in self.optimizer.param_groups for p in g['params']]
                fault = self.guard.gradient_fault(params)
                if not fault:
                    torch.nn.utils.clip_grad_value_(params, tc.grad_clip)
                    self.optimizer.step()
                    fault = self.guard.update_fault(params, self.rig.translation.detach())
                    if not fault and self.rig_size:
                        self.rig.set_size(self.rig_size)
            if self.scheduler is not None and not fault:
                self.scheduler.step()
        if fault:  # undone and counted; the caller sees the losses of the step that was not taken
            self.guard.bad_step(fault, self.model, self.optimizer, stage.name)
            return losses
        self.guard.good_step(self.model, self.optimizer)
        self.stage_step += 1
        self.global_step += 1
        self.samples_seen += len(samples)
        if self.net_average is not None and self.stage_step > stage.settings.steps - self._average_window(stage):
            self.net_average.add()
        E = self.rig.as_numpy()
        self.monitor.record(E, losses['total'])
        self.monitor.record_motion(samples)
        # arrays, not nested lists: 20 000 rows of lists were 660 000 objects for Python's garbage
        # collector to walk, a 90 ms pause of every thread (the live node's callbacks) each time
        row = {'stage': stage.name, 'global_step': self.global_step, 'losses': losses, 'extrinsics': E}
        with self._lock:
            self.log.append(row)
        dt = time.perf_counter() - t0
        converged = self.monitor.stage_converged(stage, self.stage_step)
        done = self.stage_step >= stage.settings.steps or converged
        if done and not converged and self.stage_step < stage.extend_to and self._extend_finetune(stage):
            done = False
            if self.net_average is not None:  # the mean is of the last block's tail, not of every block's
                self.net_average = TailAverage(self.net_average.modules)
        if done:
            if self.net_average is not None:  # the frozen networks of the stages after it are the mean
                self.net_average.apply()
            if stage.average_window:
                self.rig.set_extrinsics(self.monitor.window_mean())
                if self.rig_size:  # the mean of positions on a sphere lies just inside it
                    self.rig.set_size(self.rig_size)
                self.monitor.record(self.rig.as_numpy(), losses['total'])
            self.stage_ends.append(self._stage_end(stage, converged))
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
        self.guard.stage_started()

    # ---- signals --------------------------------------------------------------------------------
    def quality(self) -> Quality:
        q = self.monitor.quality()
        q.rotation_fit = {n: dict(v) for n, v in self.stage2.verdict.items()}
        q.final_uncertainty = {n: dict(v) for n, v in self.final_uncertainty.items()}
        tc = self.cfg.train
        refined = not tc.use_extrinsics or any(s.refines_extrinsics for s in self.stages)
        q.converged, q.reason = convergence_verdict(q, self.global_step, self.finished, self.stage.name,
                                                    self.cfg.ingest.min_speed, self._overlapping,
                                                    (tc.determined_std_deg, tc.determined_std_m), refined)
        return q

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

    # ---- checkpoints (file formats in checkpoints.py) --------------------------------------------
    def state_dict(self) -> dict:
        return checkpoints.trainer_state(self)

    def save_checkpoint(self, path: str | Path | None = None) -> Path | None:
        """Atomic write of the whole state to ``path`` (default <checkpoint_dir>/checkpoint.pt);
        rank 0 alone writes (the ranks hold the same state)."""
        if not self.dist.is_main:
            return None
        if path is None:
            if self.checkpoint_dir is None:
                return None
            path = self.checkpoint_dir / 'checkpoint.pt'
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        return checkpoints.atomic_save(self.state_dict(), path)

    def load_checkpoint(self, path: str | Path) -> None:
        checkpoints.restore_trainer_state(self, path)
        self.frozen.clear()
        with self._lock:
            self._snapshot = self._make_snapshot({}, 0.0)

    def save_networks(self, path: str | Path) -> None:
        checkpoints.save_networks(self.model, self.rig.names, path)

    def load_networks(self, path: str | Path) -> None:
        checkpoints.load_networks(self.model, self.rig.names, path, self.device)
        self.frozen.clear()
