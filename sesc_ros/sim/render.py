"""Vectorised CPU ray caster: textured, Lambert-shaded ground and boxes, sky at infinity.

Rays are cast through a supersampled pixel grid (anti-aliasing) with mip-mapped texture lookups;
ground-truth z-depth is cast separately at exact pixel centres (0 where the ray sees sky).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .rigs import SimCamera
from .textures import Texture, texture_bank
from .world import ROAD_HALF_WIDTH, World

SUN = np.array([0.45, -0.35, 0.82]) / np.linalg.norm([0.45, -0.35, 0.82])
CULL_RADIUS_M = 160.0
_ROAD_CELL_M = 0.25


@dataclass
class _Hits:
    t: np.ndarray       # (P,) ray parameter (= z-depth for camera rays with z = 1); inf for sky
    box: np.ndarray     # (P,) box index or -1 (ground / sky)
    axis: np.ndarray    # (P,) entering slab axis in the box frame
    normal: np.ndarray  # (P, 3) world normal


class RoadMap:
    """Top-down raster of the road surface and its dashed centre line, sampled at ground hits."""

    def __init__(self, world: World) -> None:
        lo = world.path_xy.min(0) - CULL_RADIUS_M
        hi = world.path_xy.max(0) + CULL_RADIUS_M
        self.origin = lo
        shape = np.ceil((hi - lo) / _ROAD_CELL_M).astype(int) + 1
        self.grid = np.zeros((shape[1], shape[0]), np.uint8)
        pix = np.round((world.path_xy - lo) / _ROAD_CELL_M).astype(np.int32)
        width = int(round(2 * ROAD_HALF_WIDTH / _ROAD_CELL_M))
        cv2.polylines(self.grid, [pix.reshape(-1, 1, 2)], False, 1, thickness=width)
        for i in range(0, len(pix) - 3, 6):  # 3 m dashes every 6 m
            cv2.line(self.grid, tuple(map(int, pix[i])), tuple(map(int, pix[i + 3])), 2, thickness=1)

    def lookup(self, xy: np.ndarray) -> np.ndarray:
        ij = np.round((xy - self.origin) / _ROAD_CELL_M).astype(np.int64)
        h, w = self.grid.shape
        ok = (ij[:, 0] >= 0) & (ij[:, 0] < w) & (ij[:, 1] >= 0) & (ij[:, 1] < h)
        out = np.zeros(len(xy), np.uint8)
        out[ok] = self.grid[ij[ok, 1], ij[ok, 0]]
        return out


_CORNERS = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], float)


def _box_rects(world: World, cam: SimCamera, T_world_cam: np.ndarray) -> list[tuple[int, int, int, int, int]]:
    """(box, u0, u1, v0, v1) pixel rectangles that bound each box's image; boxes out of view skipped."""
    R, origin = T_world_cam[:3, :3], T_world_cam[:3, 3]
    near = np.nonzero(np.linalg.norm(world.centre[:, :2] - origin[:2], axis=1) < CULL_RADIUS_M)[0]
    if not len(near):
        return []
    c, s = np.cos(world.yaw[near]), np.sin(world.yaw[near])
    local = _CORNERS[None] * world.half[near, None, :]  # (M, 8, 3)
    wx = c[:, None] * local[..., 0] - s[:, None] * local[..., 1] + world.centre[near, None, 0]
    wy = s[:, None] * local[..., 0] + c[:, None] * local[..., 1] + world.centre[near, None, 1]
    wz = local[..., 2] + world.centre[near, None, 2]
    pc = (np.stack([wx, wy, wz], -1) - origin) @ R  # camera coordinates (M, 8, 3)
    rects = []
    for j, m in enumerate(near):
        z = pc[j, :, 2]
        if (z <= 0.05).all():
            continue
        if (z <= 0.05).any():  # straddles the image plane: test every ray
            rects.append((int(m), 0, cam.width, 0, cam.height))
            continue
        u = cam.fx * pc[j, :, 0] / z + cam.cx
        v = cam.fy * pc[j, :, 1] / z + cam.cy
        u0, u1 = max(int(np.floor(u.min())) - 1, 0), min(int(np.ceil(u.max())) + 2, cam.width)
        v0, v1 = max(int(np.floor(v.min())) - 1, 0), min(int(np.ceil(v.max())) + 2, cam.height)
        if u0 < u1 and v0 < v1:
            rects.append((int(m), u0, u1, v0, v1))
    return rects


def _intersect(world: World, rects: list[tuple[int, int, int, int, int]], origin: np.ndarray,
               dirs: np.ndarray, ss: int) -> _Hits:
    """Cast rays ``dirs`` (h, w, 3) laid out as the image (``ss`` samples per pixel and axis)."""
    h, w, _ = dirs.shape
    t = np.full((h, w), np.inf)
    down = dirs[..., 2] < -1e-9
    tg = np.where(down, -origin[2] / np.where(down, dirs[..., 2], -1.0), np.inf)
    t[tg > 1e-6] = tg[tg > 1e-6]
    box = np.full((h, w), -1, np.int64)
    axis = np.zeros((h, w), np.int64)
    for m, u0, u1, v0, v1 in rects:
        sl = (slice(v0 * ss, v1 * ss), slice(u0 * ss, u1 * ss))
        d = dirs[sl]
        c, s = np.cos(world.yaw[m]), np.sin(world.yaw[m])
        rel = origin - world.centre[m]
        ol = np.array([c * rel[0] + s * rel[1], -s * rel[0] + c * rel[1], rel[2]])
        dl = np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1], d[..., 2]], -1)
        with np.errstate(divide='ignore', invalid='ignore'):
            inv = 1.0 / dl
            t1 = (-world.half[m] - ol) * inv
            t2 = (world.half[m] - ol) * inv
        tnear_axes = np.nan_to_num(np.minimum(t1, t2), nan=-np.inf)
        tnear = tnear_axes.max(-1)
        tfar = np.nan_to_num(np.maximum(t1, t2), nan=np.inf).min(-1)
        closer = (tfar >= tnear) & (tnear > 1e-6) & (tnear < t[sl])
        t[sl] = np.where(closer, tnear, t[sl])
        box[sl] = np.where(closer, m, box[sl])
        axis[sl] = np.where(closer, tnear_axes.argmax(-1), axis[sl])
    t, box, axis, flat = t.reshape(-1), box.reshape(-1), axis.reshape(-1), dirs.reshape(-1, 3)
    normal = np.zeros((len(t), 3))
    normal[np.isfinite(t) & (box < 0)] = (0.0, 0.0, 1.0)
    idx = np.nonzero(box >= 0)[0]
    if len(idx):
        b, ax = box[idx], axis[idx]
        c, s = np.cos(world.yaw[b]), np.sin(world.yaw[b])
        d = flat[idx]
        dl = np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1], d[:, 2]], 1)
        nl = np.zeros((len(idx), 3))
        nl[np.arange(len(idx)), ax] = -np.sign(dl[np.arange(len(idx)), ax])
        normal[idx] = np.stack([c * nl[:, 0] - s * nl[:, 1], s * nl[:, 0] + c * nl[:, 1], nl[:, 2]], 1)
    return _Hits(t, box, axis, normal)


def _sample(tex: Texture, level: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Bilinear, wrapping lookup of (u, v) in tile units at per-sample mip ``level``."""
    out = np.zeros((len(u), 3), np.float32)
    for lv in np.unique(level):
        sel = level == lv
        img = tex.levels[lv]
        h, w = img.shape[:2]
        # cv2.pyrDown keeps the even texels: texel i of level L holds what lies at texel 2^L i of
        # level 0, whose centre is half a level-0 texel in, not half a level-L texel. Without this
        # offset each level showed the texture (2^L - 1) / 2 level-0 texels further along u and v, so
        # that two cameras seeing a surface at different mip levels saw it in different places.
        half = 0.5 / 2.0 ** int(lv)
        x = (u[sel] % 1.0) * w - half
        y = (v[sel] % 1.0) * h - half
        x0, y0 = np.floor(x).astype(np.int64), np.floor(y).astype(np.int64)
        fx, fy = (x - x0)[:, None], (y - y0)[:, None]
        x0, y0, x1, y1 = x0 % w, y0 % h, (x0 + 1) % w, (y0 + 1) % h
        out[sel] = ((img[y0, x0] * (1 - fx) + img[y0, x1] * fx) * (1 - fy)
                    + (img[y1, x0] * (1 - fx) + img[y1, x1] * fx) * fy)
    return out


def _mip_level(tex: Texture, dist: np.ndarray, cos_inc: np.ndarray, focal: float) -> np.ndarray:
    footprint = dist / focal / np.maximum(cos_inc, 0.3)
    lv = np.round(np.log2(np.maximum(footprint / tex.texel_m, 1e-9)))
    return np.clip(lv, 0, len(tex.levels) - 1).astype(np.int64)


def _sky(dirs: np.ndarray) -> np.ndarray:
    d = dirs / np.linalg.norm(dirs, axis=1, keepdims=True)
    el = np.clip(d[:, 2], -0.2, 1.0)[:, None]
    horizon, zenith = np.array([0.86, 0.88, 0.93]), np.array([0.42, 0.58, 0.88])
    az = np.arctan2(d[:, 1], d[:, 0])
    clouds = 0.5 + 0.5 * np.sin(3.0 * az + 9.0 * el[:, 0]) * np.sin(5.0 * az - 4.0 * el[:, 0] + 1.3)
    base = horizon + (zenith - horizon) * np.sqrt(np.clip(el, 0.0, 1.0))
    return (base + 0.12 * clouds[:, None] * np.clip(el * 4, 0, 1)).astype(np.float32)


def _modulation(p: np.ndarray) -> np.ndarray:
    """Low-frequency world-space variation so that repeated tiles do not look identical."""
    return (1.0 + 0.10 * np.sin(0.31 * p[:, 0] + 0.17 * p[:, 1] + 0.5)
            + 0.07 * np.sin(0.11 * p[:, 0] - 0.29 * p[:, 1] + 0.23 * p[:, 2] + 2.0)).astype(np.float32)


class Renderer:
    """Renders colour images and depth maps of one world for any camera pose."""

    def __init__(self, world: World, supersample: int = 2) -> None:
        self.world = world
        self.supersample = supersample
        self.bank = texture_bank()
        self.road = RoadMap(world)

    def _shade(self, origin: np.ndarray, dirs_img: np.ndarray, rects: list, focal: float, ss: int) -> np.ndarray:
        hits = _intersect(self.world, rects, origin, dirs_img, ss)
        dirs = dirs_img.reshape(-1, 3)
        rgb = _sky(dirs)
        solid = np.isfinite(hits.t)
        p = origin + np.where(solid, hits.t, 0.0)[:, None] * dirs
        dnorm = np.linalg.norm(dirs, axis=1)
        cos_inc = np.abs((hits.normal * dirs).sum(1)) / dnorm
        dist = np.where(solid, hits.t, 0.0) * dnorm
        albedo = np.zeros_like(rgb)
        ground = solid & (hits.box < 0)
        if ground.any():
            g = np.nonzero(ground)[0]
            kind = self.road.lookup(p[g, :2])
            for k, tex_id in ((0, self.world.verge_texture), (1, self.world.ground_texture),
                              (2, self.world.ground_texture)):
                sel = g[kind == k]
                if len(sel):
                    tex = self.bank[tex_id]
                    lv = _mip_level(tex, dist[sel], cos_inc[sel], focal)
                    albedo[sel] = _sample(tex, lv, p[sel, 0] / tex.metres, p[sel, 1] / tex.metres)
            marking = g[kind == 2]
            albedo[marking] = 0.25 * albedo[marking] + 0.7
        boxed = np.nonzero(solid & (hits.box >= 0))[0]
        if len(boxed):
            b = hits.box[boxed]
            w = self.world
            c, s = np.cos(w.yaw[b]), np.sin(w.yaw[b])
            rel = p[boxed] - w.centre[b]
            q = np.stack([c * rel[:, 0] + s * rel[:, 1], -s * rel[:, 0] + c * rel[:, 1], rel[:, 2]], 1)
            ax = hits.axis[boxed]
            ua = np.where(ax == 0, q[:, 1], q[:, 0])
            va = np.where(ax == 2, q[:, 1], q[:, 2])
            phase = (b * 0.618) % 1.0
            for tex_id in np.unique(w.texture[b]):
                sel = w.texture[b] == tex_id
                tex = self.bank[tex_id]
                idx = boxed[sel]
                lv = _mip_level(tex, dist[idx], cos_inc[idx], focal)
                albedo[idx] = _sample(tex, lv, ua[sel] / tex.metres + phase[sel], -va[sel] / tex.metres)
        light = (0.55 + 0.45 * np.clip(hits.normal @ SUN, 0.0, 1.0)).astype(np.float32)
        lit = albedo * (light * _modulation(p))[:, None]
        rgb[solid] = lit[solid]
        return rgb

    def render(self, cam: SimCamera, T_world_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Float RGB (H, W, 3) in [0, 1] and z-depth (H, W) in metres (0 = sky)."""
        R, origin = T_world_cam[:3, :3], T_world_cam[:3, 3]
        rects = _box_rects(self.world, cam, T_world_cam)
        K_inv = np.linalg.inv(cam.K)
        ss, H, W = self.supersample, cam.height, cam.width
        sub = (np.arange(ss) + 0.5) / ss - 0.5
        vs = (np.arange(H)[:, None] + sub[None]).reshape(-1)
        us = (np.arange(W)[:, None] + sub[None]).reshape(-1)
        rgb = self._shade(origin, self._rays(vs, us, K_inv, R), rects, cam.fx * ss, ss)
        image = rgb.reshape(H, ss, W, ss, 3).mean((1, 3))
        centre = self._rays(np.arange(H, dtype=float), np.arange(W, dtype=float), K_inv, R)
        depth = _intersect(self.world, rects, origin, centre, 1).t
        depth[~np.isfinite(depth)] = 0.0
        return np.clip(image, 0.0, 1.0), depth.reshape(H, W).astype(np.float32)

    @staticmethod
    def _rays(vs: np.ndarray, us: np.ndarray, K_inv: np.ndarray, R: np.ndarray) -> np.ndarray:
        """World ray directions (h, w, 3) through pixel coordinates, scaled so camera z = 1."""
        v, u = np.meshgrid(vs, us, indexing='ij')
        pix = np.stack([u, v, np.ones_like(u)], -1)
        return pix @ (R @ K_inv).T
