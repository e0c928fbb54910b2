"""What the trainer shows the outside world: the estimate and the signals beside it (plain data)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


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
    # the final estimate's 1-sigma per camera and axis (method/photometric_uncertainty.py; after the curriculum)
    final_uncertainty: dict[str, dict] = field(default_factory=dict)


@dataclass
class Snapshot:
    """One consistent view of the trainer, taken under its lock (the node publishes it)."""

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
