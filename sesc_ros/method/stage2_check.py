"""Stage 2's corrections checked against the cameras' overlap (train.stage2_check, issue 15).

Stage 2 fits each camera's rotation to the pose net's ego-motion, and that ego-motion carries a bias
no statistic of its own reveals: from an exact start on a straight stereo drive the MAP update
still moved the right camera 1.28 deg (docs/benchmarks.md). Where cameras overlap, the same-time
spatial term (depth from the frozen depth net, no ego-motion) is independent evidence. A camera
keeps stage 2's change (its rotation, and its centre where train.stage2_keep moved it) only where
that term over samples spread along the drive is lower at the change than at the start, one
camera at a time, the others as decided so far.

Only the two ends are tried: fractions in between (a quarter to three quarters of the change) made
the ddad6 bench drive worse after stage 2 (1.21 -> 1.31 deg): its overlaps are small and the
neighbours' own errors and the start's translations move the spatial term's minimum by about as
much as the fraction can gain, while "did stage 2 make it worse?" is what the term answers well.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from ..sample import Batch, Sample
from .model import Forward, SescModel
from .photometric_uncertainty import (
    FrozenObjective,
    evaluating,
    extrinsics_error,
    frozen_outputs,
    perturb,
    spread_samples,
)

FRACTIONS = (0.0, 1.0)  # of each camera's stage-2 change, tried: the start, the change
SAMPLES = 16            # spread along the drive


@dataclass
class CorrectionCheck:
    """Whether the spatial term kept stage 2's change, per camera it checked."""

    kept: dict[str, float]                # camera -> fraction of the change kept: 1 (the change) or 0 (the start)
    losses: dict[str, list[float]]        # camera -> the spatial term at each of FRACTIONS


def check_corrections(model: SescModel, samples: Sequence[Sample], device: torch.device, start: Tensor,
                      cameras: Sequence[str], count: int = SAMPLES, min_speed: float = 1.0,
                      combine: Callable[[float], float] | None = None) -> CorrectionCheck | None:
    """Return each of ``cameras`` from the model's rig to ``start`` (N, 4, 4, ``T_{cam <- ref}`` in
    the order of the rig's names) where the overlap's spatial term is lower there; sets the rig.
    None when none of ``cameras`` overlaps another camera or there are no samples.
    ``combine`` (a torchrun job: the sum over ranks) joins every rank's value, so that all choose alike."""
    cams = [n for n in cameras if n in model.overlapping() and n != model.rig.reference]
    if not cams or not samples:
        return None
    with evaluating(model):
        chunks = frozen_outputs(model, spread_samples(samples, count, min_speed), device, False, 1)
        return check_with_outputs(model, chunks, start, cams, combine)


def check_with_outputs(model: SescModel, chunks: list[tuple[Batch, Forward]], start: Tensor, cameras: Sequence[str],
                       combine: Callable[[float], float] | None = None) -> CorrectionCheck:
    """``check_corrections`` for given depth (the networks', or the simulator's in a test)."""
    rig, ref = model.rig, model.ref_index
    others = [n for n in rig.names if n != rig.reference]
    start = start.detach().to(torch.float64)
    with torch.no_grad():
        delta = extrinsics_error(start, rig.stacked().detach())
    delta = torch.cat([delta[:ref], delta[ref + 1:]])  # (N-1, 6): the change per camera but the reference
    objective = FrozenObjective(model, chunks, 1, 1, False, extrinsics=start)
    alpha = torch.ones(len(others), dtype=torch.float64, device=delta.device)
    losses: dict[str, list[float]] = {}
    for n in cameras:
        j = others.index(n)
        values = []
        for f in FRACTIONS:
            alpha[j] = f
            value = objective.value((alpha[:, None] * delta).reshape(-1))
            values.append(combine(value) if combine is not None else value)
        alpha[j] = FRACTIONS[int(np.argmin(values))]
        losses[n] = [round(v, 6) for v in values]
    with torch.no_grad():
        E = perturb(start, alpha[:, None] * delta, ref).cpu().numpy()
    rig.set_extrinsics({n: E[i] for i, n in enumerate(rig.names) if n in cameras})
    return CorrectionCheck({n: float(alpha[others.index(n)]) for n in cameras}, losses)
