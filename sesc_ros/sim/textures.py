"""Surface textures from real photographs shipped with scikit-image, as mip pyramids."""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np
from skimage import data as skdata

# (name, loader, tint RGB or None for colour photos, metres covered by one texture tile)
_SOURCES = (
    ('asphalt', skdata.gravel, (0.55, 0.55, 0.58), 6.0),
    ('grass', skdata.grass, (0.45, 0.62, 0.35), 6.0),
    ('brick_red', skdata.brick, (0.85, 0.50, 0.40), 4.0),
    ('brick_sand', skdata.brick, (0.85, 0.78, 0.60), 5.0),
    ('brick_grey', skdata.brick, (0.65, 0.67, 0.72), 3.5),
    ('stone', skdata.gravel, (0.75, 0.72, 0.66), 3.0),
    ('coffee', skdata.coffee, None, 2.5),
    ('cells', skdata.immunohistochemistry, None, 3.0),
    ('rocket', skdata.rocket, None, 6.0),
    ('chelsea', skdata.chelsea, None, 2.0),
)
TEXTURE_NAMES = tuple(s[0] for s in _SOURCES)
FACADE_TEXTURES = ('brick_red', 'brick_sand', 'brick_grey', 'stone', 'rocket')
OBJECT_TEXTURES = ('coffee', 'cells', 'chelsea', 'brick_grey')


@dataclass(frozen=True)
class Texture:
    levels: tuple[np.ndarray, ...]  # mip levels, float32 (h, w, 3) in [0, 1], level 0 finest
    metres: float                   # world size of one tile

    @property
    def texel_m(self) -> float:
        return self.metres / self.levels[0].shape[1]


def _prepare(img: np.ndarray, tint: tuple[float, float, float] | None, size: int = 256) -> np.ndarray:
    img = img.astype(np.float32) / 255.0
    if img.ndim == 2:
        img = np.repeat(img[..., None], 3, axis=2)
    img = img[..., :3]
    side = min(img.shape[:2])
    img = cv2.resize(img[:side, :side], (size, size), interpolation=cv2.INTER_AREA)
    if tint is not None:
        gray = img.mean(axis=2, keepdims=True)
        img = np.clip((0.35 + 1.1 * (gray - gray.mean())) * np.asarray(tint, np.float32) * 1.6, 0, 1)
    # mirror-tile 2x2 so that the repeating tile is continuous across its borders
    half = cv2.resize(img, (size // 2, size // 2), interpolation=cv2.INTER_AREA)
    top = np.concatenate([half, half[:, ::-1]], axis=1)
    return np.ascontiguousarray(np.concatenate([top, top[::-1]], axis=0))


def _pyramid(img: np.ndarray) -> tuple[np.ndarray, ...]:
    levels = [img]
    while levels[-1].shape[0] > 4:
        levels.append(cv2.pyrDown(levels[-1]))
    return tuple(levels)


@lru_cache(maxsize=1)
def texture_bank() -> tuple[Texture, ...]:
    """All textures in the order of :data:`TEXTURE_NAMES` (loaded once per process)."""
    return tuple(Texture(_pyramid(_prepare(load(), tint)), metres) for _, load, tint, metres in _SOURCES)


def texture_id(name: str) -> int:
    return TEXTURE_NAMES.index(name)
