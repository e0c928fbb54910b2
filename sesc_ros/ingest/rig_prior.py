"""Where each camera's starting extrinsics and velocity lever arm come from, when several sources
exist: a prior file, the user's ``cameras.<name>.position``, and the /tf_static tree. The live node
decides with this; the bag path shares the tree walk (tf_tree) and the lever rule (choose_levers)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..config import Config
from .pipeline import OWN_DISTANCE, VEHICLE_DISTANCE, configured_levers
from .tf_tree import Edges, Mounting, camera_mounting, positions_in_frame

NO_PRIOR = 'none (default start: zero translation, facing from cameras.<name>.backward)'


def tf_levers(edges: Edges, mounting: Mounting, odom_frame: str) -> tuple[dict[str, np.ndarray], str]:
    """Each camera's position in the odometry's frame from the tree, with the line that says why
    there is none when there is none."""
    if not mounting.complete:
        return {}, VEHICLE_DISTANCE + ' (no /tf_static mounting of every camera)'
    if not odom_frame:
        return {}, VEHICLE_DISTANCE + ' (the odometry names no frame)'
    levers = positions_in_frame(edges, mounting, odom_frame)
    if levers is None:
        return {}, VEHICLE_DISTANCE + f' (odometry frame {odom_frame!r} is not in the cameras\' /tf_static tree)'
    return levers, OWN_DISTANCE + f' (its /tf_static position in {odom_frame!r})'


@dataclass
class RigPrior:
    """The start of a calibration: extrinsics (T_cam_from_ref) where known, lever arms, and where
    each came from (for the log, diagnostics and report)."""

    extrinsics: dict[str, np.ndarray] = field(default_factory=dict)
    sources: dict[str, str] = field(default_factory=dict)  # camera -> where its start came from
    levers: dict[str, np.ndarray] = field(default_factory=dict)
    lever_note: str = ''

    @property
    def trainer_prior(self) -> dict[str, np.ndarray] | None:
        return self.extrinsics or None

    def describe(self) -> list[str]:
        return [f'prior of {n}: {s}' for n, s in self.sources.items()] + [self.lever_note]


def choose_rig_prior(cfg: Config, names: list[str], edges: Edges, odom_frame: str,
                     file_prior: dict[str, np.ndarray] | None = None, file_source: str = '') -> RigPrior:
    """Per camera: the prior file first, then the tree (when the reference is in it too), else the
    default start."""
    frames = {c.name: c.frame_id for c in cfg.cameras}
    mounting = camera_mounting(edges, frames) if cfg.ingest.use_prior else Mounting(missing=list(names))
    from_tree = mounting.extrinsics(cfg.reference_name)
    out = RigPrior()
    for n in names:
        if file_prior and n in file_prior:
            out.extrinsics[n], out.sources[n] = file_prior[n], f'prior file {file_source}'
        elif n in from_tree and (not file_prior or cfg.reference_name in from_tree):
            out.extrinsics[n], out.sources[n] = from_tree[n], f'{cfg.tf_topic} ({frames[n]} in {mounting.root})'
        else:
            out.sources[n] = NO_PRIOR
    if out.extrinsics and cfg.reference_name not in out.extrinsics:
        out.extrinsics[cfg.reference_name] = np.eye(4)
    out.levers, out.lever_note = choose_levers(cfg, edges, mounting, odom_frame)
    return out


def choose_levers(cfg: Config, edges: Edges, mounting: Mounting,
                  odom_frame: str) -> tuple[dict[str, np.ndarray], str]:
    """Lever arms: ``cameras.<name>.position`` first, then the tree; with the line for the log."""
    if not cfg.ingest.lever_arm:
        return {}, VEHICLE_DISTANCE + ' (ingest.lever_arm is false)'
    configured = configured_levers(cfg)
    if configured:
        return configured, OWN_DISTANCE + ' (cameras.<name>.position)'
    return tf_levers(edges, mounting, odom_frame)


def needs_tree(cfg: Config, names: list[str], file_prior: dict[str, np.ndarray] | None) -> bool:
    """Whether the tree could still add anything: a camera without a prior, or lever arms."""
    if not cfg.ingest.use_prior:
        return False
    uncovered = not file_prior or any(n not in file_prior for n in names)
    return uncovered or (cfg.ingest.lever_arm and not configured_levers(cfg))


def tree_complete(cfg: Config, edges: Edges, odom_frame: str) -> bool:
    """Every camera mounted, and the lever arms settled (given, not wanted, or found in the tree)."""
    mounting = camera_mounting(edges, {c.name: c.frame_id for c in cfg.cameras})
    if not mounting.complete:
        return False
    levers, _ = choose_levers(cfg, edges, mounting, odom_frame)
    return bool(levers) or not cfg.ingest.lever_arm
