"""Plain data flowing from ingest to the trainer: one rig sample = every camera at t-1, t, t+1."""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np
import torch
from torch import Tensor


@dataclass
class Sample:
    images: np.ndarray     # (N, 3, H, W, 3) uint8 RGB, frames ordered t-1, t, t+1
    K: np.ndarray          # (N, 3, 3) intrinsics at the training resolution
    dist: np.ndarray       # (N, 2) metres each camera travelled over [t-1, t] and [t, t+1] (from stamps)
    stamp_ns: int          # header stamp of the reference camera at t
    speed: float           # m/s at t (signed)
    yaw_rate: float        # rad/s at t (0 when odometry does not give it)
    sequence: int = 0      # which drive / bag it came from (per-sequence residuals)
    turn: np.ndarray | None = None  # (N, 2) radians turned over [t-1, t] and [t, t+1] (|integral of the
    #                                 angular rates| between the stamps); None when the odometry gives none
    hires: np.ndarray | None = None  # (N, 3, f H, f W, 3) uint8 RGB, the same frames at a stage's higher
    #                                  resolution (train.stages.<s>.resolution = f); None without one
    motion: np.ndarray | None = None  # (N, 2, 4) the vehicle's motion over each camera's two intervals:
    #                                   signed metres along the odometry frame's x, then the turn vector
    #                                   (rad); the distance at another lever arm (method/lever_arms.py)
    stamps: np.ndarray | None = None  # (N, 3) int64 ns, each camera's header stamps at t-1, t, t+1 (its
    #                                   capture times: a rig frame's images need not share one instant)

    @property
    def hires_factor(self) -> int:
        """The multiple of the training resolution that ``hires`` holds (1: none)."""
        return 1 if self.hires is None else self.hires.shape[2] // self.images.shape[2]

    @property
    def nbytes(self) -> int:
        extra = sum(a.nbytes for a in (self.turn, self.hires, self.motion, self.stamps) if a is not None)
        return int(self.images.nbytes + self.K.nbytes + self.dist.nbytes + extra)


@dataclass
class Batch:
    images: Tensor         # (B, N, 3, 3, H, W) float in [0, 1]
    K: Tensor              # (B, N, 3, 3)
    dist: Tensor           # (B, N, 2)
    speed: Tensor          # (B,)
    yaw_rate: Tensor       # (B,)
    sequence: Tensor       # (B,) int64
    turn: Tensor | None = None      # (B, N, 2) radians turned (0 where unknown)
    has_turn: Tensor | None = None  # (B,) bool: the sample's odometry gives angular rates
    hires: Tensor | None = None     # (B, N, 3, 3, f H, f W) float in [0, 1]: the frames at a higher resolution
    motion: Tensor | None = None    # (B, N, 2, 4) the vehicle's motion (Sample.motion); None unless every sample has it
    times: Tensor | None = None     # (B, N, 3) each camera's capture stamps at t-1, t, t+1 in seconds from the
    #                                 reference's at t (Sample.stamps); None unless every sample has them

    @property
    def size(self) -> tuple[int, int]:
        return self.images.shape[0], self.images.shape[1]

    def select(self, idx: list[int]) -> Batch:
        """The samples ``idx`` of the batch as a batch of their own."""
        return Batch(*(None if (v := getattr(self, f.name)) is None else v[idx] for f in fields(self)))


def _frames(arrays: list[np.ndarray], device: torch.device) -> Tensor:
    """(N, 3, H, W, 3) uint8 per sample -> (B, N, 3, 3, H, W) float in [0, 1] on ``device``."""
    return torch.from_numpy(np.stack(arrays)).to(device).permute(0, 1, 2, 5, 3, 4).float() / 255.0


def collate(samples: list[Sample], device: torch.device, with_hires: bool = False) -> Batch:
    """A batch on ``device``; ``with_hires``: also the samples' frames at the higher resolution."""
    imgs = _frames([s.images for s in samples], device)
    K = torch.from_numpy(np.stack([s.K for s in samples])).float().to(device)
    dist = torch.from_numpy(np.stack([s.dist for s in samples])).float().to(device)
    speed = torch.tensor([s.speed for s in samples], dtype=torch.float32, device=device)
    yaw = torch.tensor([s.yaw_rate for s in samples], dtype=torch.float32, device=device)
    seq = torch.tensor([s.sequence for s in samples], dtype=torch.int64, device=device)
    turn = has_turn = None
    if any(s.turn is not None for s in samples):
        zero = np.zeros_like(samples[0].dist)
        turn = torch.from_numpy(np.stack([s.turn if s.turn is not None else zero for s in samples])).float().to(device)
        has_turn = torch.tensor([s.turn is not None for s in samples], device=device)
    hires = motion = None
    if with_hires and all(s.hires is not None for s in samples):
        hires = _frames([s.hires for s in samples], device)
    if all(s.motion is not None for s in samples):
        motion = torch.from_numpy(np.stack([s.motion for s in samples])).float().to(device)
    times = None
    if all(s.stamps is not None for s in samples):  # int64 differences first: ns since 1970 overflow float32
        rel = np.stack([s.stamps - np.int64(s.stamp_ns) for s in samples])
        times = torch.from_numpy(rel.astype(np.float64) * 1e-9).float().to(device)
    return Batch(imgs, K, dist, speed, yaw, seq, turn, has_turn, hires, motion, times)
