"""The static world along a drive: ground plane plus oriented boxes (facades, parked cars, poles)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .textures import FACADE_TEXTURES, OBJECT_TEXTURES, texture_id
from .trajectory import Trajectory

ROAD_HALF_WIDTH = 3.2  # metres from the driven path kept free of obstacles


@dataclass(frozen=True)
class World:
    """Boxes with yaw-only orientation: ``centre`` (M, 3), ``half`` (M, 3), ``yaw`` (M,),
    ``texture`` (M,) ids into the texture bank; the ground is z = 0 with ``ground_texture``."""

    centre: np.ndarray
    half: np.ndarray
    yaw: np.ndarray
    texture: np.ndarray
    ground_texture: int
    verge_texture: int
    path_xy: np.ndarray  # (P, 2) samples of the driven path (for road / verge shading)

    @property
    def size(self) -> int:
        return len(self.yaw)


def _path_samples(traj: Trajectory, margin_m: float, step_m: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Path points and headings every ``step_m`` metres, extended straight by ``margin_m`` at both ends."""
    xy = np.stack([traj.x, traj.y], 1)
    seg = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if s[-1] < step_m:  # a (nearly) stationary drive: still build a street around it
        s = np.array([0.0, step_m])
        xy = np.array([xy[0], xy[0] + step_m * np.array([np.cos(traj.yaw[0]), np.sin(traj.yaw[0])])])
        yaw = np.array([traj.yaw[0], traj.yaw[0]])
    else:
        yaw = traj.yaw
    q = np.arange(0.0, s[-1], step_m)
    px, py = np.interp(q, s, xy[:, 0]), np.interp(q, s, xy[:, 1])
    pyaw = np.interp(q, s, yaw)
    n = int(margin_m / step_m)
    back = np.arange(n, 0, -1) * step_m
    fwd = np.arange(1, n + 1) * step_m
    pre = np.stack([px[0] - back * np.cos(pyaw[0]), py[0] - back * np.sin(pyaw[0])], 1)
    post = np.stack([px[-1] + fwd * np.cos(pyaw[-1]), py[-1] + fwd * np.sin(pyaw[-1])], 1)
    pts = np.concatenate([pre, np.stack([px, py], 1), post])
    heads = np.concatenate([np.full(n, pyaw[0]), pyaw, np.full(n, pyaw[-1])])
    return pts, heads


def build_world(traj: Trajectory, seed: int = 0, margin_m: float = 80.0, parked_cars: bool = True) -> World:
    """Street scenery along ``traj``: facades on both sides, parked cars, poles; nothing on the road."""
    rng = np.random.default_rng(seed + 7919)
    pts, heads = _path_samples(traj, margin_m)
    centres, halves, yaws, texs = [], [], [], []
    facade_ids = [texture_id(n) for n in FACADE_TEXTURES]
    object_ids = [texture_id(n) for n in OBJECT_TEXTURES]
    pole_id = texture_id('stone')

    def add(i: int, side: float, offset: float, along: float, half: tuple[float, float, float], tex: int) -> None:
        h = heads[i]
        fwd, left = np.array([np.cos(h), np.sin(h)]), np.array([-np.sin(h), np.cos(h)])
        c = pts[i] + fwd * along + left * side * offset
        centres.append((c[0], c[1], half[2]))
        halves.append(half)
        yaws.append(h + rng.normal(0, 0.03))
        texs.append(tex)

    for side in (-1.0, 1.0):
        i = 0
        while i < len(pts):  # facades: a row of buildings with small gaps
            length = rng.uniform(8.0, 22.0)
            depth, height = rng.uniform(5.0, 12.0), rng.uniform(5.0, 18.0)
            setback = rng.uniform(7.5, 12.0)
            add(i, side, setback + depth / 2, length / 2, (length / 2, depth / 2, height / 2),
                int(rng.choice(facade_ids)))
            i += int(length + rng.uniform(0.0, 5.0))
        if parked_cars:
            i = int(rng.uniform(0, 10))
            while i < len(pts):
                add(i, side, rng.uniform(4.3, 5.0), 0.0, (2.2, 0.9, 0.75), int(rng.choice(object_ids)))
                i += int(rng.uniform(7.0, 25.0))
        i = int(rng.uniform(0, 15))
        while i < len(pts):  # poles / posts
            add(i, side, rng.uniform(5.6, 6.4), 0.0, (0.15, 0.15, rng.uniform(2.0, 3.5)), pole_id)
            i += int(rng.uniform(12.0, 25.0))

    centre, half, yaw = np.array(centres), np.array(halves), np.array(yaws)
    # drop anything whose footprint comes within the road corridor (inner side of curves)
    radius = np.hypot(half[:, 0], half[:, 1])
    d = np.linalg.norm(centre[:, None, :2] - pts[None], axis=2)
    near = d < radius[:, None] + ROAD_HALF_WIDTH
    keep = np.ones(len(yaw), bool)
    for m in np.nonzero(near.any(1))[0]:  # exact check in the box frame for the candidates
        c, s = np.cos(yaw[m]), np.sin(yaw[m])
        rel = pts[near[m]] - centre[m, :2]
        local = np.abs(np.stack([c * rel[:, 0] + s * rel[:, 1], -s * rel[:, 0] + c * rel[:, 1]], 1))
        gap = np.maximum(local - half[m, :2], 0.0)
        if np.any(np.linalg.norm(gap, axis=1) < ROAD_HALF_WIDTH):
            keep[m] = False
    return World(centre[keep], half[keep], yaw[keep], np.array(texs)[keep],
                 texture_id('asphalt'), texture_id('grass'), pts)
