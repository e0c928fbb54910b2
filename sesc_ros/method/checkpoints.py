"""Checkpoint files: the whole trainer state for an exact resume, or the networks alone (stage 1)."""

from __future__ import annotations

import os
import pickle
from dataclasses import replace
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


def _load(path: str | Path, device, what: str) -> dict:
    """torch.load with weights_only; a file that is not ours becomes one MethodError line."""
    try:
        state = torch.load(path, map_location=device, weights_only=True)
    except FileNotFoundError:
        raise MethodError(f'{path}: {what} not found') from None
    except pickle.UnpicklingError as exc:
        if 'unsupported global' in str(exc).lower():
            # weights_only refused an object other than tensors and plain containers: never load it anyway
            raise MethodError(f'{path}: not a {what} written by sesc_ros (it holds Python objects; refused '
                              'without running any of it)') from None
        raise MethodError(f'{path}: not a readable {what} (not a torch file, or truncated)') from None
    except (RuntimeError, EOFError, OSError, ValueError) as exc:
        raise MethodError(f'{path}: not a readable {what} ({type(exc).__name__}: {str(exc).splitlines()[0]})') from None
    if not isinstance(state, dict):
        raise MethodError(f'{path}: not a {what} written by sesc_ros')
    return state


def _load_weights(module: torch.nn.Module, weights: dict, path: str | Path, what: str) -> None:
    try:
        module.load_state_dict(weights)
    except RuntimeError as exc:  # missing / unexpected keys or shapes: another rig, resolution or network size
        first = next((line.strip() for line in str(exc).splitlines()[1:] if line.strip()), str(exc))
        raise MethodError(f'{path}: {what} does not fit this configuration (other cameras, network size or '
                          f'version): {first}') from None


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
        # a stage-1 fine-tune extended past its configured length, and the gains that extended it
        'stage_steps': [s.settings.steps for s in tr.stages],
        'finetune_gains': list(tr.finetune_gains),
        'final_uncertainty': dict(tr.final_uncertainty),
        # R_{ref <- base} of velocity scaling at the estimated positions (train.levers_from_estimate)
        'lever_frame': tr.lever_frame if tr.lever_frame is not None else torch.zeros(0),
        # the networks' weights averaged so far over the stage's last steps (train.stages.X.average_nets)
        'net_average': tr.net_average.state_dict() if tr.net_average is not None else {},
    }


def restore_trainer_state(tr: Trainer, path: str | Path) -> None:
    """Load a :func:`trainer_state` file into ``tr`` (same cameras and curriculum)."""
    state = _load(path, tr.device, 'checkpoint')
    if state.get('format') != TRAINER_FORMAT:
        raise MethodError(f'{path}: not a sesc checkpoint (format {state.get("format")!r}, '
                          f'expected {TRAINER_FORMAT!r})')
    configured = [s.name for s in tr.stages]
    done = len(state['stages'])
    finished_before = int(state['progress'][0]) >= done
    # a run may be continued by stages added after its own (e.g. polish on a finished calibration)
    if configured[:done] != state['stages']:
        raise MethodError(f'{path}: checkpoint stages {state["stages"]} differ from the configured curriculum')
    weights = dict(state['model'])
    # written before the polish learned a depth scale: none learned
    weights.setdefault('depth_log_scale', torch.zeros_like(tr.model.depth_log_scale))
    _load_weights(tr.model, weights, path, 'checkpoint')
    tr.stage_index, tr.stage_step, tr.global_step, tr.samples_seen = (int(v) for v in state['progress'])
    tr.optimizer = None
    if not tr.finished and state['optimizer'] and not finished_before:
        tr.configure_stage()
        assert tr.optimizer is not None
        tr.optimizer.load_state_dict(state['optimizer'])
        if tr.scheduler is not None and state.get('scheduler'):
            tr.scheduler.load_state_dict(state['scheduler'])
        if tr.net_average is not None and state.get('net_average'):
            tr.net_average.load_state_dict(state['net_average'])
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
    tr.finetune_gains = list(state.get('finetune_gains', []))
    tr.final_uncertainty = dict(state.get('final_uncertainty', {})) if tr.finished else {}
    for i, steps in enumerate(state.get('stage_steps', [])):
        stage = tr.stages[i]
        if stage.extend_to and steps != stage.settings.steps:  # only an extension; other lengths are the config's
            tr.stages[i] = replace(stage, settings=replace(stage.settings, steps=min(int(steps), stage.extend_to)))
    if finished_before and not tr.finished:  # the added stage starts its own window
        mon.clear_window()
    fit_start = state.get('fit_start')
    tr.stage2.fit_start = fit_start.to(tr.device) if fit_start is not None and fit_start.numel() else None
    lever_frame = state.get('lever_frame')  # absent in checkpoints written before it existed
    if lever_frame is not None and lever_frame.numel():
        tr.follow_levers(lever_frame.cpu().numpy())


def save_networks(model: SescModel, names: list[str], path: str | Path) -> None:
    """Depth + pose weights only (e.g. a stage-1 checkpoint to ship for fast calibrations)."""
    state = {'format': NETWORKS_FORMAT, 'depth_net': model.depth_net.state_dict(),
             'pose_net': model.pose_net.state_dict(), 'pose_bias': model.pose_bias.detach().clone(),
             'cameras': list(names)}
    atomic_save(state, path)


def load_networks(model: SescModel, names: list[str], path: str | Path, device) -> None:
    state = _load(path, device, 'networks checkpoint')
    if state.get('format') != NETWORKS_FORMAT:
        raise MethodError(f'{path}: not a sesc networks checkpoint (format {state.get("format")!r}, '
                          f'expected {NETWORKS_FORMAT!r})')
    _load_weights(model.depth_net, state['depth_net'], path, 'networks checkpoint')
    _load_weights(model.pose_net, state['pose_net'], path, 'networks checkpoint')
    # per-camera pose biases carry over by camera name (a new camera starts from zero)
    with torch.no_grad():
        for i, name in enumerate(state.get('cameras', [])):
            if name in names:
                model.pose_bias[names.index(name)] = state['pose_bias'][i]
