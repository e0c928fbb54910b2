"""Stage 2: the full-batch rotation fit to the frozen pose net's ego-motion, and the guard after it."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import torch
from torch import Tensor

from ..config import TrainConfig
from ..sample import Sample, collate
from .geometry import euler_to_matrix, make_transform, matrix_to_axis_angle, matrix_to_euler
from .losses.pose_consistency import eliminate_translation, pose_consistency_loss, rotation_fit, yaw_gain
from .model import SescModel
from .position_uncertainty import position_information, position_std_m, undetermined_position
from .rotation_uncertainty import (
    AXES,
    map_rotation,
    rotation_information,
    std_deg,
    undetermined,
    with_systematic_error,
)

MAX_MOTION_SAMPLES = 4096  # stage 2 optimises over at most this many samples' ego-motion
NO_PRIOR_SIGMA_DEG = 90.0  # the start's uncertainty without a prior: the facing direction, to a quarter turn
# The pose net's ego-motion is biased, not just noisy: stage 2's error on the simulated drives was
# 1.1 deg (ddad6 bench drive, mean), 1.6 deg (demo), 1.3 deg (straight highway stereo from an exact
# start), against information floors of a few hundredths (docs/benchmarks.md). The MAP update
# counts this much error per axis that more samples do not average away.
SYSTEMATIC_DEG = 1.0
MIN_ODOMETRY_TURN_DEG = 0.1  # guard: the yaw-gain test needs this much odometry turning per frame (RMS)
BLIND_POSE_NET_RATIO = 0.5  # guard: pose net follows less than this share of the odometry's yaw
MAX_DIRECTION_RES_DEG = 20.0  # guard: direction-of-travel residual that no rigid rig leaves


def signed_yaw(s: Sample, ref: int) -> tuple[float, float]:
    """Yaw turned from frame t to t-1 and to t+1 [rad], from the odometry (0 when it gives none)."""
    # without a turn from ingest: |yaw rate| x the frame interval (distance / speed)
    turned = s.turn[ref] if s.turn is not None else abs(s.yaw_rate) * s.dist[ref] / max(abs(s.speed), 1e-3)
    sign = math.copysign(1.0, s.yaw_rate)
    return -sign * float(turned[0]), sign * float(turned[1])


class RotationStage:
    """Holds stage 2's ego-motion cache, the rotations it started from, and the guard's verdict."""

    def __init__(self, prior_sigma_deg: dict[str, float] | None = None) -> None:
        # each camera's start, 1 sigma per axis: the MAP update keeps what the ego-motion
        # determines less well than this (NO_PRIOR_SIGMA_DEG for a camera without a prior)
        self.prior_sigma_deg = dict(prior_sigma_deg or {})
        self.motion: Tensor | None = None        # (M, N, 2, 4, 4) ego-motion of the samples, float64
        self.fit_start: Tensor | None = None     # rig rotations when stage 2 began (the guard's fallback)
        self.odometry_yaw: Tensor | None = None  # (M, 2) signed yaw turned to frames t-1 / t+1
        self.odometry_sign: Tensor | None = None  # (M,) +1 driving forward, -1 reversing
        self.verdict: dict[str, dict] = {}       # the guard's verdict per camera

    def motion_cache(self, model: SescModel, source: Sequence[Sample], seed: int, device,
                     on_samples=None, gather=None) -> Tensor:
        """Ego-motion of every sample (up to MAX_MOTION_SAMPLES) from the frozen pose net, float64.
        ``gather`` (rows of every rank, in a torchrun job) joins the ranks' ego-motion, so the fit
        does not depend on how many ranks share the samples."""
        if self.motion is None:
            n = len(source)
            idx = np.arange(n)
            if n > MAX_MOTION_SAMPLES:
                idx = np.sort(np.random.default_rng(seed).choice(n, MAX_MOTION_SAMPLES, replace=False))
            chunks = []
            model.pose_net.eval()
            ref = model.ref_index
            with torch.no_grad():
                yaw, sign = [], []
                for a in range(0, len(idx), 8):
                    samples = [source[int(i)] for i in idx[a:a + 8]]
                    chunks.append(model.predict_poses(collate(samples, device)).double())
                    if on_samples is not None:
                        on_samples(samples)
                    yaw += [signed_yaw(s, ref) for s in samples]
                    sign += [1.0 if s.speed >= 0 else -1.0 for s in samples]
            self.motion = torch.cat(chunks)
            self.odometry_yaw = torch.tensor(yaw, dtype=torch.float64)
            self.odometry_sign = torch.tensor(sign, dtype=torch.float64)
            if gather is not None:
                self.motion, self.odometry_yaw = gather(self.motion), gather(self.odometry_yaw)
                self.odometry_sign = gather(self.odometry_sign)
        return self.motion

    def turning(self, ref: int) -> tuple[float | None, float | None]:
        """Over the cached ego-motion: the share of the odometry's turning that the reference
        camera's ego-rotation follows (``yaw_gain``), and the odometry's turning per frame [deg, RMS];
        (None, None) without odometry yaw, (None, 0) on straight driving."""
        assert self.motion is not None, 'motion_cache first'
        yaw = self.odometry_yaw
        if yaw is None:
            return None, None
        expected = math.degrees(float(yaw.square().mean().sqrt()))
        return (yaw_gain(self.motion[:, ref, :, :3, :3], yaw) if expected > 0 else None), expected

    def loss(self, model: SescModel, tc: TrainConfig) -> tuple[Tensor, dict[str, Tensor]]:
        """Pose consistency over the cached ego-motion, translations eliminated in closed form."""
        assert self.motion is not None, 'motion_cache first'
        P = self.motion
        rig, ref = model.rig, model.ref_index
        R = rig.rotations()
        t = eliminate_translation(R, P, ref, rig.translations().detach())
        return pose_consistency_loss(make_transform(R, t), P, ref, tc.pose_rot_weight, tc.pose_trans_weight)

    def guard(self, model: SescModel, enabled: bool) -> None:
        """End of stage 2: keep of the fit only what the ego-motion determined.

        Per camera and axis, the fit's change from the start is weighed against the start's
        uncertainty by the information the ego-motion carries (a MAP update,
        rotation_uncertainty.map_rotation): on straight driving the roll about the direction of
        travel stays at the start while pitch and yaw follow the direction of travel. Whole fits
        are refused where the ego-motion itself is not to be trusted: every camera keeps its
        start when the reference's ego-rotation follows less than half of the odometry's turning
        with one consistent axis (``yaw_gain``: the net is blind to turning, or has the odometry's
        angle but not the axis; its information would look fine); a camera keeps its start when
        its direction of travel misses the reference's by more than any rigid rig allows.
        """
        assert self.motion is not None, 'motion_cache first'
        rig, ref = model.rig, model.ref_index
        P = self.motion
        with torch.no_grad():
            rot_res, dir_res, magnitude = rotation_fit(rig.rotations(), P, ref)
        seen = math.degrees(float(magnitude))
        gain, expected = self.turning(ref)
        if gain is not None and expected >= MIN_ODOMETRY_TURN_DEG and gain < BLIND_POSE_NET_RATIO:
            rig_reason = (f'pose net follows {gain:.2f} of the odometry\'s {expected:.3f} deg/frame of turning: '
                          'not trained enough')
        else:
            rig_reason = ''
        with torch.no_grad():  # what the ego-motion determined, per axis, at the fit
            R_fit = rig.rotations()
            t_fit = eliminate_translation(R_fit, P, ref, rig.translations().detach())
            info = rotation_information(R_fit, t_fit, P, ref)
            lever = position_information(R_fit, t_fit, P, ref)
            R_start = euler_to_matrix(self.fit_start) if self.fit_start is not None else None
        for i, name in enumerate(rig.others):
            k = rig.names.index(name)
            direction = math.degrees(float(dir_res[k]))
            reason = rig_reason or (f'direction of travel {direction:.1f} deg off: fits no rigid rig'
                                    if direction > MAX_DIRECTION_RES_DEG else '')
            kept = bool(enabled and reason and R_start is not None)
            floor = std_deg(info[k], information=True)
            sigma = self.prior_sigma_deg.get(name, NO_PRIOR_SIGMA_DEG)
            data = with_systematic_error(info[k], SYSTEMATIC_DEG)
            # the rotation's uncertainty: the start's where it is kept, the data's without the guard
            posterior = dict.fromkeys(AXES, sigma) if kept else std_deg(data, information=True)
            change: dict[str, list[float]] = {}
            if kept:
                with torch.no_grad():
                    rig.euler[i] = self.fit_start[i]
            elif enabled and R_start is not None:
                with torch.no_grad():
                    R_map, cov = map_rotation(R_start[i], R_fit[k], data, sigma)
                    fit_delta = matrix_to_axis_angle(R_start[i].transpose(-1, -2) @ R_fit[k])
                    kept_delta = matrix_to_axis_angle(R_start[i].transpose(-1, -2) @ R_map)
                    rig.euler[i] = matrix_to_euler(R_map)
                posterior = std_deg(cov)
                change = {a: [round(math.degrees(float(f)), 4), round(math.degrees(float(m)), 4)]
                          for a, f, m in zip(AXES, fit_delta, kept_delta, strict=True)}
            free = undetermined(info[k])
            self.verdict[name] = {'rotation_residual_deg': round(math.degrees(float(rot_res[k])), 4),
                                  'rotation_residual_ratio': round(float(rot_res[k] / magnitude.clamp_min(1e-12)), 4),
                                  'direction_residual_deg': round(direction, 3),
                                  'ego_rotation_deg': round(seen, 4),
                                  'odometry_rotation_deg': round(expected, 4) if expected is not None else None,
                                  'yaw_gain': round(gain, 4) if gain is not None else None,
                                  'kept_start': kept,
                                  'reason': reason or 'ego-motion consistent' + (
                                      f'; undetermined: {", ".join(free)} (weighed against the start)' if free else ''),
                                  'rotation_std_floor_deg': {a: round(v, 4) for a, v in floor.items()},
                                  'rotation_std_deg': {a: round(v, 4) for a, v in posterior.items()},
                                  'prior_sigma_deg': sigma,
                                  # per axis [deg]: the fit's change from the start, and the change kept
                                  'change_fit_kept_deg': change,
                                  'undetermined': free,
                                  # what the motion alone says of the camera's centre in the reference
                                  # frame (the spatial term does better for a camera that overlaps another)
                                  'position_std_motion_m': {a: round(v, 4) for a, v in
                                                            position_std_m(lever[k]).items()},
                                  'position_undetermined': undetermined_position(lever[k])}
