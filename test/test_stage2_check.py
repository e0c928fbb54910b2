"""Stage 2's corrections checked against the cameras' overlap (method/stage2_check.py), with the
simulator's depth on a small stereo drive: a change that takes an exact start away from the truth is
undone, one that takes a start nearer the truth is kept."""

import math

import numpy as np
import pytest
import torch
from conftest import dummy_sample, true_chunks

from sesc_ros.ingest.sample_buffer import SampleBuffer
from sesc_ros.method.photometric_uncertainty import extrinsics_error, perturb, spread_samples
from sesc_ros.method.stage2_check import check_with_outputs


def _moved(E: torch.Tensor, ref: int, pitch: float = 0.0, yaw: float = 0.0, roll: float = 0.0) -> torch.Tensor:
    """The stereo rig ``E`` with the right camera turned by pitch / yaw / roll [deg]."""
    d = torch.tensor([[*map(math.radians, (pitch, yaw, roll)), 0.0, 0.0, 0.0]], dtype=torch.float64)
    return perturb(E, d, ref)


@pytest.mark.parametrize(('start', 'fit', 'kept'), [
    ((0.0, 0.0, 0.0), (0.6, 0.8, 0.4), 0.0),    # an exact start, a biased pose net: the change undone
    ((0.6, 0.8, 0.4), (0.0, 0.0, 0.0), 1.0),    # a start 1.1 deg off brought to the truth: kept
    ((0.2, 0.0, 0.2), (-0.6, 0.0, -0.6), 0.0),  # an overshoot to further off than the start: undone
    ((0.8, 0.0, 0.8), (-0.3, 0.0, -0.3), 1.0),  # one that ends nearer: kept
])
def test_the_overlap_keeps_stage_2s_change_only_where_it_fits_the_views_better_than_the_start(
        stereo_truth, start, fit, kept):
    truth = stereo_truth
    model, names = truth.trainer.model, truth.names
    ref, right = model.ref_index, names.index('right')
    E_true = torch.from_numpy(np.stack([truth.ground_truth.camera(n).T_cam_from_ref for n in names]))
    E_fit, E_start = _moved(E_true, ref, *fit), _moved(E_true, ref, *start)
    model.rig.set_extrinsics({n: E_fit[i].numpy() for i, n in enumerate(names)})
    check = check_with_outputs(model, true_chunks(truth), E_start, ['right'])
    assert check.kept == {'right': kept}, check.losses
    err = extrinsics_error(model.rig.stacked().detach(), E_fit if kept else E_start)[right]
    assert math.degrees(float(err[:3].norm())) < 1e-6 and float(err[3:].norm()) < 1e-9


def test_the_samples_spread_along_a_live_buffer_are_read_by_index():
    # the node's SampleBuffer wraps its index (it never raises IndexError): iterating it never ends
    buffer = SampleBuffer(max_bytes=1 << 30)
    for i in range(10):
        buffer.append(dummy_sample(2, seed=i))
    picked = spread_samples(buffer, 4, min_speed=1.0)
    assert len(picked) == 4
