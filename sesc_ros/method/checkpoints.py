"""Checkpoint files: the whole trainer state for an exact resume, or the networks alone (stage 1)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch

from .errors import MethodError

if TYPE_CHECKING:
    from .model import SescModel
    from .trainer import Trainer

TRAINER_FORMAT = 'sesc_checkpoint/1'
NETWORKS_FORMAT = 'sesc_networks/1'


def atomic_save(state: dict, path: str | Path) -> Path:
    """torch.save through a temporary file: a crash mid-save never leaves a truncated checkpoint."""
    path = Path(path)
    tmp = path.with_suffix(path.suffix + '.tmp')
    torch.save(state, tmp)
    os.replace(tmp, path)
    return path


def trainer_state(tr: Trainer) -> dict:
    """Everything a resume needs, as tensors and plain containers (loadable with weights_only)."""
    mon, st2 = tr.monitor, tr.stage2
    return {
        'format': TRAINER_FORMAT,
        'model': tr.model.state_dict(),
        'optimizer': tr.optimizer.state_dict() if tr.optimizer is not None else {},
        'scheduler': tr.scheduler.state_dict() if tr.scheduler is not None else {},
        'progress': torch.tensor([tr.stage_index, tr.stage_step, tr.global_step, tr.samples_seen]),
        'stages': [s.name for s in tr.stages],
        'history': [torch.from_numpy(np.stack([h[n] for n in tr.rig.names])) for h in mon.history],
        'loss_history': torch.tensor(list(mon.loss_history), dtype=torch.float64),
        'motion_history': torch.tensor(list(mon.motion_history), dtype=torch.float64).reshape(-1, 2),
        'fit_start': st2.fit_start if st2.fit_start is not None else torch.zeros(0),
        'rotation_fit': st2.verdict,
        'stage_ends': list(tr.stage_ends),
    }


def restore_trainer_state(tr: Trainer, path: str | Path) -> None:
    """Load a :func:`trainer_state` file into ``tr`` (same cameras and curriculum)."""
    state = torch.load(path, map_location=tr.device, weights_only=True)
    if state.get('format') != TRAINER_FORMAT:
        raise MethodError(f'{path}: not a sesc checkpoint')
    if state['stages'] != [s.name for s in tr.stages]:
        raise MethodError(f'{path}: checkpoint stages {state["stages"]} differ from the configured curriculum')
    tr.model.load_state_dict(state['model'])
    tr.stage_index, tr.stage_step, tr.global_step, tr.samples_seen = (int(v) for v in state['progress'])
    tr.optimizer = None
    if not tr.finished and state['optimizer']:
        tr.configure_stage()
        assert tr.optimizer is not None
        tr.optimizer.load_state_dict(state['optimizer'])
        if tr.scheduler is not None and state.get('scheduler'):
            tr.scheduler.load_state_dict(state['scheduler'])
    mon = tr.monitor
    mon.history.clear()
    for h in state['history']:
        mon.history.append({n: h[i].numpy() for i, n in enumerate(tr.rig.names)})
    mon.loss_history.clear()
    mon.loss_history.extend(state['loss_history'].tolist())
    mon.motion_history.clear()
    mon.motion_history.extend(tuple(r) for r in state['motion_history'].tolist())
    tr.stage2.verdict = dict(state.get('rotation_fit', {}))
    tr.stage_ends = list(state.get('stage_ends', []))  # absent in checkpoints written before it existed
    fit_start = state.get('fit_start')
    tr.stage2.fit_start = fit_start.to(tr.device) if fit_start is not None and fit_start.numel() else None


def save_networks(model: SescModel, names: list[str], path: str | Path) -> None:
    """Depth + pose weights only (e.g. a stage-1 checkpoint to ship for fast calibrations)."""
    state = {'format': NETWORKS_FORMAT, 'depth_net': model.depth_net.state_dict(),
             'pose_net': model.pose_net.state_dict(), 'pose_bias': model.pose_bias.detach().clone(),
             'cameras': list(names)}
    atomic_save(state, path)


def load_networks(model: SescModel, names: list[str], path: str | Path, device) -> None:
    state = torch.load(path, map_location=device, weights_only=True)
    if state.get('format') != NETWORKS_FORMAT:
        raise MethodError(f'{path}: not a sesc networks checkpoint')
    model.depth_net.load_state_dict(state['depth_net'])
    model.pose_net.load_state_dict(state['pose_net'])
    # per-camera pose biases carry over by camera name (a new camera starts from zero)
    with torch.no_grad():
        for i, name in enumerate(state.get('cameras', [])):
            if name in names:
                model.pose_bias[names.index(name)] = state['pose_bias'][i]
