"""The four-stage SESC curriculum as data (paper Table I): what trains, which losses, which
optimiser and learning rates, how long, and when to move on. CPU-sized step counts."""

from __future__ import annotations

from dataclasses import dataclass, replace

from ..config import StageConfig, TrainConfig
from .errors import MethodError


@dataclass(frozen=True)
class Stage:
    name: str
    train_depth: bool
    train_pose: bool
    train_extrinsics: bool
    losses: frozenset[str]   # subset of {temporal, spatial, smooth, pose_consistency}
    optimizer: str           # adam | sgd
    settings: StageConfig
    full_batch_motion: bool = False  # stage 2: ego-motion of every sample from the frozen pose net, then
    #                                  optimise rotations full-batch with translations eliminated
    schedule: str = 'constant'       # constant | cosine (decay to 1e-3 of the rate over the stage)
    extend_to: int = 0               # stage 1 fine-tune: may be extended up to this many steps while the
    #                                  pose net is blind to the rig's turning (Trainer._extend_finetune) ...
    extend_by: int = 0               # ... in blocks of this many steps (FINETUNE_STEPS once per drive)
    average_window: bool = False     # end the stage at each camera's mean pose over its last train.window
    #                                  steps (iterate averaging: a constant rate jitters around the minimum)
    keep_scale: bool = False         # hold the rig's size (RMS camera distance from the reference) where the
    #                                  stage found it: frozen depth and same-time views cannot tell a depth
    #                                  scale error from a rig scale error, only the velocity can (stages 3-4)
    hold_rotations: bool = False     # the stage moves the cameras' positions alone, their rotations held
    learn_depth_scale: bool = False  # the frozen depth times a learned scale per camera, set by the temporal
    #                                  term (metric through the velocity): the spatial term then sets every
    #                                  baseline at the velocity's scale, not at the frozen depth's

    @property
    def needs_depth(self) -> bool:
        return bool(self.losses & {'temporal', 'spatial', 'smooth'})

    @property
    def extension_block(self) -> int:
        """Steps a stage-1 fine-tune goes on by when it is extended (extend_by; FINETUNE_STEPS unset)."""
        return self.extend_by or FINETUNE_STEPS

    @property
    def refines_extrinsics(self) -> bool:
        """Whether the stage trains the extrinsics against the images (stage 3 on; not stage 2's
        rotations from the ego-motion)."""
        return self.train_extrinsics and not self.full_batch_motion

    @property
    def needs_poses(self) -> bool:
        """Whether a step needs the pose net's ego-motion (not for same-time spatial pairs alone)."""
        spatio_temporal = 'spatial' in self.losses and self.settings.spatial_frames != 1
        return self.train_pose or spatio_temporal or bool(self.losses & {'temporal', 'pose_consistency'})


# Stages 3 / 4 / polish at 1200 / 300 / 400 steps (session 11, docs/benchmarks.md "The polish as the
# default"): against 1200 / 900 / - on two held-out ddad6 drives 0.063 / 0.066 m -> 0.042 / 0.043 m
# in 320 s less training, on three stereo drives 4.8 -> 4.3 mm mean (one drive worse: 3.9 -> 9.5 mm).
# Stage 4 at 600 since session 34 (docs/benchmarks.md "Session 34"): with the bottom rows in the spatial
# term (crop_bottom 0) its networks go on turning the cameras right after 300 steps; from the same states
# after stage 3, then the polish: ddad6 seed 7 0.0144 m / 0.214 deg -> 0.0168 / 0.155 (900: 0.0113 /
# 0.138), seed 13 0.0250 / 0.215 -> 0.0227 / 0.185, stereo seed 8 0.0025 / 0.045 -> 0.0059 / 0.009.
# The compiled kernels paid for it (ddad6: 67 s more wall a default run).
STEPS_END_TO_END = 600
# Early stop: a stage that trains the extrinsics ends before its cap once no camera moved more than
# tol_deg / tol_m over the last train.window steps (after min_steps); docs/benchmarks.md has the curve.
TOL_ROTATION_DEG = 0.001  # stage 2: full-batch and noise-free, so a small change means a stationary point
# Stages 3 / 4: an Adam step moves a parameter by about its rate, so the tolerance scales with
# lr_extrinsics (1e-3 / 1e-4). Measured on the stereo bench drive: stage 4 at 10x stage 3's
# tolerance stopped after 302 steps at 0.0129 m while the error was still falling 0.5 mm / 50 steps.
TOL_DEG, TOL_M = 0.02, 0.002
TOL_DEG_END_TO_END, TOL_M_END_TO_END = 0.002, 0.0002
MIN_STEPS_PHOTOMETRIC = 300
# Stage 4 takes the temporal term at the finest decoder scale only: it trains the depth net and
# nothing downstream reads the coarse scale. Measured in session 18 (docs/benchmarks.md), on the
# ddad6 bench drive (seeds 0, 1) and the stereo one (seeds 0-3): the same errors within the seed
# spread, stage-4 steps 1.2-1.3x cheaper. `temporal_scales=2` restores both scales. Stage 3 keeps
# both for now: at the finest alone its step is 1.36x cheaper and six full runs ended as accurate,
# but test_distributed's short two-drive run, whose recovered 30 mm per-drive residual sits at its
# 20 mm bound (20.8 mm), read 20.0 mm with it; that needs a longer look than one run.
TEMPORAL_SCALES_END_TO_END = 1
# Stage 4 trains the networks at the paper's 1e-5. 1e-4 was measured in session 22 (docs/benchmarks.md)
# and is not the default: from the same states after stage 3 with a prior it cut the rotation error
# (ddad6 0.269 -> 0.247 deg over 5 runs, stereo 0.047 -> 0.024 over 6) at the same translation, but
# from no prior the stereo pair's baseline drifted with the depth (2.4 / 5.9 mm -> 16.4 / 12.9 mm,
# 0.060 deg over issue 14's 0.05).
LR_NETS_END_TO_END = 1e-5
# ... except where every camera starts from a prior (build_curriculum(prior=True)): there stage 4
# trains the networks at 1e-4 and holds the rig's size where stage 3 left it. Session 23
# (docs/benchmarks.md), from the same states after stage 3, two drives per rig: stereo (6 runs)
# 4.95 mm / 0.047 deg (three runs over 0.05 deg) -> 5.65 mm / 0.024 deg (none over), ddad6 (5 runs)
# 0.0411 m / 0.269 deg -> 0.0408 m / 0.252 deg. From no prior the size kept did not stop the stereo
# baseline drifting in the polish (2.4-6.5 mm -> 9.9-18.8 mm on three runs), so runs without a prior
# keep the paper's rate.
LR_NETS_END_TO_END_WITH_PRIOR = 1e-4
# ... and the polish after it moves the extrinsics at 3e-3 instead of 1e-3. Session 24
# (docs/benchmarks.md), from the same states after that stage 4, training seed 0: ddad6 (seeds 7, 13)
# 0.0338 / 0.0483 m -> 0.0237 / 0.0328 m, rotation 0.236 / 0.150 -> 0.230 / 0.150 deg (along-track z
# 33 -> 18.5 mm), where the polish at 1e-3 hit its 400-step cap with the translation still falling
# (1200 steps at 1e-3 reached 0.025 / 0.029 m); the stereo pair (seeds 8, 9) 4.0 / 3.7 mm -> 4.9 /
# 3.5 mm, its polish still ending on its tolerance after about 340 steps. Training seed 1 on seed 7:
# 0.0372 -> 0.0269 m, but 0.249 -> 0.276 deg. Not measured from no prior, which keeps 1e-3.
LR_POLISH_WITH_PRIOR = 3e-3
# A stage above the training resolution (the polish at 2x where the cameras' images hold it) turns the
# cameras at a tenth of its rate unless train.stages.<s>.lr_rotations gives one: 3e-3 is 3 mm but
# 0.17 deg a unit step, and at 2x Adam's first steps threw a six-camera rig's rear cameras 0.3-0.56 deg
# about their optical axes on three of six sample orders (0.33-0.40 deg at the end, against 0.14-0.17
# on the other three). At a tenth, two ddad6 drives rendered at 320 x 192, three orders each:
# 0.0134 m / 0.140 deg and 0.0180 / 0.162 (one rate: 0.0162 / 0.223 and 0.0303 / 0.306;
# docs/benchmarks.md "Session 40"). At 1x the rate made no difference (session 36), so a bag at the
# training resolution keeps one rate.
HIRES_ROTATION_RATE = 0.1
STAGES: tuple[Stage, ...] = (
    Stage('monodepth', True, True, False, frozenset({'temporal', 'smooth'}), 'adam',
          StageConfig('monodepth', steps=3000, lr_nets=3e-4)),
    Stage('rotation', False, False, True, frozenset({'pose_consistency'}), 'sgd',
          StageConfig('rotation', steps=600, lr_extrinsics=0.1, min_steps=150, tol_deg=TOL_ROTATION_DEG),
          full_batch_motion=True, schedule='cosine'),
    Stage('extrinsics', False, True, True, frozenset({'temporal', 'spatial', 'pose_consistency'}), 'adam',
          StageConfig('extrinsics', steps=1200, lr_nets=2e-4, lr_extrinsics=1e-3, min_steps=MIN_STEPS_PHOTOMETRIC,
                      tol_deg=TOL_DEG, tol_m=TOL_M)),
    Stage('end_to_end', True, True, True, frozenset({'temporal', 'spatial', 'smooth', 'pose_consistency'}),
          'adam', StageConfig('end_to_end', steps=STEPS_END_TO_END, lr_nets=LR_NETS_END_TO_END, lr_extrinsics=1e-4,
                              min_steps=MIN_STEPS_PHOTOMETRIC, tol_deg=TOL_DEG_END_TO_END, tol_m=TOL_M_END_TO_END,
                              temporal_scales=TEMPORAL_SCALES_END_TO_END)),
    # Not in the paper: the extrinsics alone against the frozen networks' spatial term, 4 samples a
    # step. On the ddad6 bench drive it took a finished default calibration from 0.063 m / 0.34 deg to
    # 0.041 m / 0.24 deg in 400 steps, where stage 4's 900 steps bought 5 mm; with the
    # pose-consistency term added it drifted to 0.075 m / 0.64 deg (docs/benchmarks.md,
    # scripts/extrinsics_polish_probe.py). A constant rate travelled further than a cosine decay
    # (ddad6: 0.041 against 0.050 m after 400 steps) but jittered between 1 and 5 mm on the stereo
    # pair: the stage ends at its last window's mean. Measured and not the default: same-time pairs
    # alone (spatial_frames 1: along-track 7 mm off on a stereo drive) and a kept rig size (scale
    # kept: ddad6 0.063 m instead of 0.043 m; its along-track correction changes the rig's size).
    Stage('polish', False, False, True, frozenset({'spatial'}), 'adam',
          StageConfig('polish', steps=400, lr_extrinsics=1e-3, batch_size=4, min_steps=MIN_STEPS_PHOTOMETRIC,
                      tol_deg=TOL_DEG, tol_m=TOL_M), average_window=True),
)
STAGE_NAMES = tuple(s.name for s in STAGES)
# Stage 1 from networks this project trained (train.init_checkpoint) is a short fine-tune to the
# rig's images and velocities, not a pretraining: 3000 steps only from scratch (docs/benchmarks.md).
# On a rig the networks never saw it goes on in blocks of FINETUNE_STEPS while the pose net follows
# too little of the odometry's turning (train.finetune_min_yaw_gain / finetune_max_steps).
FINETUNE_STEPS = 150
SCHEDULES = ('constant', 'cosine')


RESOLUTIONS = (0, 1, 2, 4)


def _check_resolution(stage: Stage, settings: StageConfig) -> None:
    """A stage above the training resolution refines the extrinsics against the frozen networks'
    resized depth (their ego-motion as it is): it trains nothing else."""
    where = f'train.stages.{stage.name}.resolution'
    if settings.resolution not in RESOLUTIONS:
        raise MethodError(f'{where}: {settings.resolution} is not one of {RESOLUTIONS[1:]}')
    if settings.resolution <= 1:
        return
    if stage.train_depth or stage.train_pose or (stage.losses - {'temporal'}) != frozenset({'spatial'}):
        raise MethodError(f'{where}: only a stage that trains the extrinsics alone on the spatial term '
                          '(polish) runs above the training resolution')


def _with_depth_scale(stage: Stage, choice: str) -> Stage:
    """``train.stages.<stage>.depth_scale``: camera adds the temporal term (at the finest scale, all
    it needs to set a scale) and the per-camera depth scale; fixed removes both."""
    where = f'train.stages.{stage.name}.depth_scale'
    if choice not in ('', 'camera', 'fixed'):
        raise MethodError(f'{where}: {choice!r} is not camera or fixed')
    if choice == 'camera' and not stage.learn_depth_scale:
        if stage.train_depth or 'spatial' not in stage.losses:
            raise MethodError(f'{where}: camera needs a stage with the depth net frozen and the spatial term')
        settings = replace(stage.settings, temporal_scales=stage.settings.temporal_scales or 1)
        return replace(stage, learn_depth_scale=True, losses=stage.losses | {'temporal'}, settings=settings)
    if choice == 'fixed' and stage.learn_depth_scale:
        return replace(stage, learn_depth_scale=False, losses=stage.losses - {'temporal'})
    return stage


def hires_factor(train: TrainConfig) -> int:
    """The input pipeline's second resolution, as a multiple of the training one (1: none)."""
    return max([s.settings.resolution for s in build_curriculum(train)] + [1])


def _for_a_prior(stage: Stage) -> Stage:
    """Stage 4's and the polish's table entries for a run whose every camera starts from a prior (the
    config still wins): stage 4 trains the networks faster at the rig's size, the polish moves faster."""
    if stage.name == 'end_to_end':
        settings = replace(stage.settings, lr_nets=LR_NETS_END_TO_END_WITH_PRIOR)
        return replace(stage, settings=settings, keep_scale=True)
    if stage.name == 'polish':
        return replace(stage, settings=replace(stage.settings, lr_extrinsics=LR_POLISH_WITH_PRIOR))
    return stage


def _choice(stage: str, key: str, value: str, yes: str, default: bool) -> bool:
    """A two-way stage option (``yes`` or free) as a flag; '' keeps the table's ``default``."""
    if value and value not in (yes, 'free'):
        raise MethodError(f'train.stages.{stage}.{key}: {value!r} is not {yes} or free')
    return value == yes if value else default


def drive_scale(train: TrainConfig, drives: int) -> int:
    """The multiple of one drive's length that the per-drive lengths (stage 1's extension blocks, stage
    3's minimum) take over ``drives`` drives (per rank under torchrun): the drives, at most
    train.drive_scale_max."""
    return max(1, min(int(drives), max(int(train.drive_scale_max), 1)))


def _per_drive(stage: Stage, settings: StageConfig, scale: int) -> StageConfig:
    """Stage 3 (the pose net trained with the extrinsics) takes its minimum once per drive of ``scale``,
    so that its early stop cannot come before each drive was seen about as often as alone (three
    stereo drives at one drive's minimum stopped it after 309 steps). Stage 4 keeps its length: at twice
    it two ddad6 drives' rear cameras turned further (0.322 deg against 0.221; docs/benchmarks.md
    "Session 39"); stage 2 and the polish fit the extrinsics alone."""
    if scale <= 1 or stage.name != 'extrinsics':
        return settings
    return replace(settings, min_steps=settings.min_steps * scale)


def build_curriculum(train: TrainConfig, prior: bool = False, drives: int = 1) -> list[Stage]:
    """The table with the config's per-stage overrides applied and skipped stages removed.
    ``prior``: every camera starts from a prior, which changes stage 4's and the polish's entries (_for_a_prior).
    ``drives``: the drives of one calibration (per rank): a stage-1 fine-tune that goes on (the
    networks do not know the rig) does so by one block per drive, and stage 3's minimum scales with
    them (``_per_drive``). Three stereo drives fine-tuned for 300 steps left the depth's scale 4-7 %
    off (the baseline 24-40 mm off after stage 3 on two training seeds; 0.1-25 mm with the blocks
    scaled, 0.0146 / 0.0089 m at the end against 0.0064 / 0.0009 m). The first block stays one
    drive's: a rig the networks know passes the check after it, as the ddad6 one does (its result
    to the digit). A length the config gives is kept."""
    scale = drive_scale(train, drives)
    for name in list(train.skip_stages) + list(train.stages):
        if name not in STAGE_NAMES:
            raise MethodError(f'train.stages/skip_stages: unknown stage {name!r} (stages: {", ".join(STAGE_NAMES)})')
    out = []
    for stage in STAGES:
        if stage.name in train.skip_stages:
            continue
        if not train.use_extrinsics:  # SESC-dagger: extrinsics never used, only the per-camera terms
            if stage.train_extrinsics and not stage.train_depth:
                continue
            stage = replace(stage, train_extrinsics=False, losses=stage.losses - {'spatial', 'pose_consistency'})
        elif prior:
            stage = _for_a_prior(stage)
        over = train.stages.get(stage.name)
        length_given = over is not None and bool(over.steps)
        settings = stage.settings
        extend_to = extend_by = 0
        if stage.name == 'monodepth' and train.init_checkpoint:
            settings = replace(settings, steps=FINETUNE_STEPS)
            if train.finetune_min_yaw_gain > 0 and not length_given:
                extend_by = FINETUNE_STEPS * scale
                extend_to = FINETUNE_STEPS + max(train.finetune_max_steps - FINETUNE_STEPS, 0) * scale
        if not length_given:
            settings = _per_drive(stage, settings, scale)
        schedule, keep_scale, hold_rotations = stage.schedule, stage.keep_scale, stage.hold_rotations
        if over is not None:
            changes = {k: v for k, v in over.__dict__.items()
                       if k not in ('name', 'schedule', 'scale', 'rotations', 'depth_scale') and v}
            if over.steps and not (over.tol_deg or over.tol_m):  # an explicit length is run to the end
                changes.update(tol_deg=0.0, tol_m=0.0)
            settings = replace(settings, **changes)
            if over.schedule and over.schedule not in SCHEDULES:
                raise MethodError(f'train.stages.{stage.name}.schedule: {over.schedule!r} is not one of {SCHEDULES}')
            schedule = over.schedule or schedule
            keep_scale = _choice(stage.name, 'scale', over.scale, 'kept', keep_scale)
            hold_rotations = _choice(stage.name, 'rotations', over.rotations, 'held', hold_rotations)
            stage = _with_depth_scale(stage, over.depth_scale)
        if settings.spatial_frames not in (0, 1, 3):
            raise MethodError(f'train.stages.{stage.name}.spatial_frames: {settings.spatial_frames} is not 1 '
                              '(time t alone) or 3 / 0 (t-1, t, t+1)')
        _check_resolution(stage, settings)
        if settings.steps <= 0:  # a stage that is off by default (polish) until given a length
            continue
        out.append(replace(stage, settings=settings, schedule=schedule, extend_to=extend_to, extend_by=extend_by,
                           keep_scale=keep_scale, hold_rotations=hold_rotations))
    return out
