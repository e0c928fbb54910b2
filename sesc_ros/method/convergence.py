"""Windows of the extrinsics, losses and motion over the last steps: early stopping and the verdict."""

from __future__ import annotations

import collections
import math

import numpy as np

from ..transforms import rotation_angle_deg
from .curriculum import Stage
from .snapshot import Quality

TURNING_YAW_RATE = 0.05  # rad/s: a sample counts as turning above this
# how the verdicts begin that say what the data left open (the node WARNs on them, not on "running")
WARN_REASONS = ('vehicle (nearly) stopped', 'straight-line driving only', 'undetermined:', 'uncertain:')


class ConvergenceMonitor:
    """Keeps the last ``window`` steps; says whether a stage may stop and whether "converged" holds."""

    def __init__(self, window: int) -> None:
        self.window = window
        # extrinsics per step: the last window + 1 for the change and spread signals, two windows
        # for the early stop's drift (one deque, so that a checkpoint restores both)
        self.history: collections.deque = collections.deque(maxlen=2 * window + 1)
        self.loss_history: collections.deque = collections.deque(maxlen=window)
        self.motion_history: collections.deque = collections.deque(maxlen=window)  # (speed, yaw rate)

    def record(self, extrinsics: dict[str, np.ndarray], loss: float) -> None:
        self.history.append(extrinsics)
        self.loss_history.append(loss)

    def record_motion(self, samples) -> None:
        self.motion_history.extend((s.speed, s.yaw_rate) for s in samples)

    def clear_window(self) -> None:
        """A new stage starts a new window (motion is kept: it describes the data, not the stage)."""
        self.history.clear()
        self.loss_history.clear()

    def _window(self) -> list[dict[str, np.ndarray]]:
        """The extrinsics of the last ``window`` + 1 steps."""
        return list(self.history)[-(self.window + 1):]

    def window_change(self) -> tuple[dict[str, float], dict[str, float]]:
        """Rotation [deg] and translation [m] change of each camera from the window's first step to its last."""
        window = self._window()
        if len(window) < 2:
            return {}, {}
        a, b = window[0], window[-1]
        rot = {n: rotation_angle_deg(a[n][:3, :3], b[n][:3, :3]) for n in b}
        trans = {n: float(np.linalg.norm(a[n][:3, 3] - b[n][:3, 3])) for n in b}
        return rot, trans

    def drift(self) -> tuple[dict[str, float], dict[str, float]]:
        """Rotation [deg] and translation [m] of each camera's mean pose over the last ``window``
        steps against its mean over the ``window`` before: how far the estimate travels per window
        once the step-to-step noise of a stochastic optimiser is averaged out."""
        steps = list(self.history)[-2 * self.window:]
        if len(steps) < 2 * self.window:
            return {}, {}
        early, late = steps[:self.window], steps[self.window:]
        rot, trans = {}, {}
        for n in steps[-1]:
            (Ra, ta), (Rb, tb) = _mean_pose([h[n] for h in early]), _mean_pose([h[n] for h in late])
            rot[n], trans[n] = rotation_angle_deg(Ra, Rb), float(np.linalg.norm(ta - tb))
        return rot, trans

    def window_mean(self) -> dict[str, np.ndarray]:
        """Each camera's mean pose (4, 4) over the last ``window`` steps (empty before any step)."""
        return mean_extrinsics(list(self.history)[-self.window:])

    def stage_converged(self, stage: Stage, stage_step: int) -> bool:
        """A stage that trains the extrinsics may stop once, after its minimum, the mean pose of
        every camera moved less than tol_deg / tol_m from one window to the next. (The change from
        the window's first step to its last, the earlier test, measured the optimiser's noise: a
        stage whose error had long stopped falling ran to its cap.)"""
        s = stage.settings
        if not stage.train_extrinsics or not (s.tol_deg or s.tol_m):
            return False
        if stage_step < max(s.min_steps, 2 * self.window):
            return False
        rot, trans = self.drift()
        if not rot:
            return False
        return (not s.tol_deg or max(rot.values()) < s.tol_deg) and (not s.tol_m or max(trans.values()) < s.tol_m)

    def quality(self) -> Quality:
        """The window's signals; the caller adds the verdict."""
        q = Quality()
        q.rot_change_deg, q.trans_change_m = self.window_change()
        window = self._window()
        if len(window) >= 2:
            last = window[-1]
            for n in last:
                rots = [rotation_angle_deg(h[n][:3, :3], last[n][:3, :3]) for h in window]
                q.rot_spread_deg[n] = float(np.sqrt(np.mean(np.square(rots))))
                q.trans_spread_m[n] = float(np.linalg.norm(np.std([h[n][:3, 3] for h in window], axis=0)))
        if len(self.loss_history) >= 4:
            y = np.asarray(self.loss_history)
            slope = np.polyfit(np.arange(len(y)), y, 1)[0]
            q.loss_trend = float(slope * len(y) / (abs(y.mean()) + 1e-12))
        if self.motion_history:
            m = np.asarray(self.motion_history)
            q.mean_speed = float(np.abs(m[:, 0]).mean())
            q.turning_fraction = float((np.abs(m[:, 1]) > TURNING_YAW_RATE).mean())
        return q


def mean_extrinsics(steps: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """Each camera's mean pose (4, 4) over ``steps`` of extrinsics (empty for no steps)."""
    out = {}
    for n in steps[-1] if steps else []:
        R, t = _mean_pose([h[n] for h in steps])
        out[n] = np.eye(4)
        out[n][:3, :3], out[n][:3, 3] = R, t
    return out


def _mean_pose(poses: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """The chordal mean rotation (the nearest rotation to the mean matrix) and the mean translation."""
    stack = np.stack(poses)
    U, _, Vt = np.linalg.svd(stack[:, :3, :3].mean(0))
    R = U @ np.diag([1.0, 1.0, np.linalg.det(U @ Vt)]) @ Vt
    return R, stack[:, :3, 3].mean(0)


def _undetermined(q: Quality, names: set[str] | None = None, position: bool = False) -> list[str]:
    """'camera axis/axis' for each camera (of ``names``) whose rotation stage 2 found undetermined;
    with ``position``, also 'camera position axis/axis' where its ego-motion left the position open."""
    out = []
    for n, v in q.rotation_fit.items():
        if names is not None and n not in names:
            continue
        if v.get('undetermined'):
            out.append(f'{n} {"/".join(v["undetermined"])}')
        if position and v.get('position_undetermined'):
            out.append(f'{n} position {"/".join(v["position_undetermined"])}')
    return out


def uncertain_axes(final: dict[str, dict], bounds: tuple[float, float]) -> list[str]:
    """'camera axis (sigma)' for every axis of the final estimate whose 1-sigma is above its bound
    (deg for rotations, m for positions)."""
    out = []
    for n, v in final.items():
        for key, bound, unit in (('rotation_std_deg', bounds[0], 'deg'), ('position_std_m', bounds[1], 'm')):
            wide = [(a, s) for a, s in v.get(key, {}).items() if not s <= bound]
            if wide:
                out.append(f'{n} {"/".join(a for a, _ in wide)} ({", ".join(f"{a} {s:.3g} {unit}" for a, s in wide)})')
    return out


def convergence_verdict(q: Quality, global_step: int, finished: bool, stage_name: str,
                        min_speed: float, overlapping: set[str] | None = None,
                        bounds: tuple[float, float] = (1.0, 0.1), refined: bool = True) -> tuple[bool, str]:
    """Converged only when the curriculum is done, the estimate is still, the drive excited it and
    the final estimate's uncertainty is within ``bounds`` (deg, m; 1 sigma per axis).

    ``refined``: whether the curriculum holds a stage that trains the extrinsics against the images
    (stage 3 on); one of stages 1-2 alone never trained a translation, so its end is not "converged".

    ``overlapping``: cameras that share a view with another (the spatial term constrains their
    rotation and position); a camera outside it whose rotation or position the ego-motion left
    undetermined in stage 2 is never "converged": nothing else determines that axis."""
    if global_step == 0:
        return False, 'not started'
    if q.mean_speed < min_speed:
        return False, 'vehicle (nearly) stopped: no supervision'
    if q.turning_fraction < 0.1:
        free = _undetermined(q)
        return False, ('straight-line driving only: roll about the direction of travel and translation '
                       'are unobservable' + (f' (stage 2: {", ".join(free)} undetermined)' if free else '')
                       + '; drive turns in both directions')
    if not finished:
        return False, f'curriculum running (stage {stage_name})'
    if not refined:
        return False, ('no stage after stage 2 ran (train.skip_stages): the translations are the start\'s, '
                       'the rotations stage 2\'s')
    rot = max(q.rot_change_deg.values(), default=math.inf)
    trans = max(q.trans_change_m.values(), default=math.inf)
    if rot > 0.05 or trans > 0.01:
        return False, f'still moving: {rot:.3f} deg / {trans:.4f} m over the last window'
    free = _undetermined(q, set(q.rotation_fit) - (overlapping or set()), position=True)
    if free:
        return False, (f'undetermined: {", ".join(free)} (no overlap with another camera, and too little '
                       'turning for the ego-motion: they stay near the start); drive turns in both directions '
                       '(a position along the turning axis, the height, needs pitching or rolling motion)')
    wide = uncertain_axes(q.final_uncertainty, bounds)
    if wide:
        return False, (f'uncertain: {"; ".join(wide)} above {bounds[0]:g} deg / {bounds[1]:g} m (1 sigma of the final '
                       'estimate): the images determine it less well; a longer drive with more turns, '
                       'or a start known that well (a prior), helps')
    return True, 'curriculum complete, parameters stable, motion sufficiently exciting'
