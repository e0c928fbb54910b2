"""Planar vehicle drives: speed and curvature profiles integrated into base_link poses."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

KINDS = ('urban', 'highway', 'stops', 'reverse', 'turns_early')
_INTEGRATION_HZ = 1000.0


@dataclass(frozen=True)
class Trajectory:
    """Densely integrated drive; query poses and twists at any time in [0, duration]."""

    t: np.ndarray      # (N,) seconds
    x: np.ndarray
    y: np.ndarray
    yaw: np.ndarray
    speed: np.ndarray  # forward speed in base_link (m/s), negative when reversing
    yaw_rate: np.ndarray

    @property
    def duration(self) -> float:
        return float(self.t[-1])

    def _interp(self, arr: np.ndarray, times: np.ndarray) -> np.ndarray:
        return np.interp(times, self.t, arr)

    def pose(self, times: np.ndarray | float) -> np.ndarray:
        """(..., 4, 4) ``T_{world <- base_link}`` at the given times."""
        times = np.asarray(times, dtype=float)
        x, y, yaw = self._interp(self.x, times), self._interp(self.y, times), self._interp(self.yaw, times)
        T = np.zeros((*times.shape, 4, 4))
        c, s = np.cos(yaw), np.sin(yaw)
        T[..., 0, 0], T[..., 0, 1], T[..., 1, 0], T[..., 1, 1] = c, -s, s, c
        T[..., 2, 2] = T[..., 3, 3] = 1.0
        T[..., 0, 3], T[..., 1, 3] = x, y
        return T

    def twist(self, times: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        times = np.asarray(times, dtype=float)
        return self._interp(self.speed, times), self._interp(self.yaw_rate, times)


def _smooth(a: np.ndarray, seconds: float) -> np.ndarray:
    n = max(int(seconds * _INTEGRATION_HZ), 1)
    kernel = np.ones(n) / n
    padded = np.concatenate([np.full(n, a[0]), a, np.full(n, a[-1])])
    return np.convolve(padded, kernel, mode='same')[n:-n]


def _curvature_profile(t: np.ndarray, rng: np.random.Generator, kappa_max: float,
                       straight_s: tuple[float, float], turn_s: tuple[float, float]) -> np.ndarray:
    kappa = np.zeros_like(t)
    now, turning = 0.0, False
    while now < t[-1]:
        length = rng.uniform(*(turn_s if turning else straight_s))
        if turning:
            k = rng.uniform(0.4, 1.0) * kappa_max * rng.choice([-1.0, 1.0])
            kappa[(t >= now) & (t < now + length)] = k
        now += length
        turning = not turning
    return _smooth(kappa, 1.0)


def make_trajectory(kind: str = 'urban', seconds: float = 20.0, seed: int = 0,
                    start_speed: float | None = None) -> Trajectory:
    """A drive of ``kind``: urban (curvy, 6-12 m/s), highway (straight, ~25 m/s),
    stops (urban with full stops), reverse (urban with a reversing segment), turns_early (urban
    turns for the first quarter, then straight at the same speeds: what a FIFO buffer forgets)."""
    if kind not in KINDS:
        raise ValueError(f'trajectory: unknown kind {kind!r} (known: {", ".join(KINDS)})')
    if not seconds > 0:
        raise ValueError(f'seconds: duration must be positive, got {seconds}')
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, seconds + 1.0 / _INTEGRATION_HZ, 1.0 / _INTEGRATION_HZ)
    phase = rng.uniform(0, 2 * np.pi)
    if kind == 'highway':
        speed = 25.0 + 1.5 * np.sin(2 * np.pi * t / 17.0 + phase)
        kappa = _curvature_profile(t, rng, 1.0 / 800.0, (4.0, 8.0), (3.0, 6.0))
    else:
        speed = 9.0 + 3.0 * np.sin(2 * np.pi * t / 11.0 + phase)
        kappa = _curvature_profile(t, rng, 1.0 / 22.0, (1.5, 3.0), (2.0, 3.5))
    if kind == 'stops':  # decelerate to a full stop, wait, pull away: every ~10 s
        envelope = np.ones_like(t)
        for start in np.arange(max(seconds * 0.3, 3.0), seconds - 1.0, 10.0):
            stop = (t >= start) & (t < start + 3.0)
            envelope[stop] = 0.0
        envelope = _smooth(envelope, 2.0)
        speed = speed * envelope
        kappa = kappa * envelope
    if kind == 'reverse':  # drive forward, stop, reverse slowly in a straight line, stop, drive on
        mid = seconds * 0.4
        profile = np.ones_like(t)
        profile[(t >= mid) & (t < mid + 4.0)] = -0.3
        profile = _smooth(profile, 1.5)
        speed = speed * profile
        kappa = np.where(profile < 0.5, 0.0, kappa)
    if kind == 'turns_early':
        kappa = kappa * _smooth((t < 0.25 * seconds).astype(float), 1.0)
    if start_speed is not None:
        speed = speed - speed[0] + start_speed
    yaw_rate = speed * kappa
    dt = 1.0 / _INTEGRATION_HZ
    yaw = np.concatenate([[0.0], np.cumsum(0.5 * (yaw_rate[1:] + yaw_rate[:-1]) * dt)])
    vx, vy = speed * np.cos(yaw), speed * np.sin(yaw)
    x = np.concatenate([[0.0], np.cumsum(0.5 * (vx[1:] + vx[:-1]) * dt)])
    y = np.concatenate([[0.0], np.cumsum(0.5 * (vy[1:] + vy[:-1]) * dt)])
    return Trajectory(t, x, y, yaw, speed, yaw_rate)
