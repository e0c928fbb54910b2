"""The same losses and extrinsics on a fixed seed as the stored reference, to float tolerance.

The reference (test/data/fixed_seed_reference.json) was recorded with ``python test/fixed_seed.py
--write`` before the package layout moved (issue 12), which matched it to the last bit. The batched
view-synthesis losses (issue 19) sum the same per-pixel values in another order: the first step of
each stage still matches exactly, later ones within float rounding carried through the optimiser.
Re-recorded in session 8 when stage 2 began to keep only what its ego-motion determines (a MAP
update, issue 15): stages 1-2 and the photometric terms matched the old reference within these
tolerances, the pose-consistency terms of stages 3-4 did not (a deliberately different rig).
Re-recorded in session 9 (issue 14): the tiny rig has no prior, so its stage 3 now moves the
translations at the travel rate and stages 3-4 leave the pose-consistency translation term out;
its stages 1-2 and the whole sample-bag run (a /tf_static prior) matched the old reference exactly.
Extended in session 11, when the polish became a default stage: the four stages' steps matched the
old reference exactly and the polish's steps were appended.
Re-recorded in session 12, when stage 2 began to place the start's camera centres by a rule
(train.stage2_keep common) instead of keeping t: stages 1-2 matched exactly; from stage 3 on the
sample bag's rig is a deliberately different one (the tiny rig has no prior, zero translations,
and matched exactly throughout).
Session 15: the sample-bag run re-recorded alone (``fixed_seed.py --write sample_bag``) when stage 2's
change began to be checked against the overlap (train.stage2_check): its stages 1-2 matched the old
reference within 2e-5, from stage 3 on the rig is a deliberately different one. The tiny rig (no
prior, so never checked) keeps the reference of the machine that recorded it.
Session 23: the sample-bag run re-recorded alone when stage 4 from a prior began to train the networks
at 1e-4 with the rig's size kept: its steps up to stage 4 matched the old reference within 2e-5 (this
machine's rounding), the polish after the faster stage-4 step did not (6.3e-4: another state).
Session 24: the sample-bag run re-recorded alone when the polish from a prior began to move the
extrinsics at 3e-3: every step's losses matched the old reference exactly, the final extrinsics
(after the polish's update) did not.
"""

import json
import math

import numpy as np
from fixed_seed import REFERENCE, sample_bag_run, tiny_run

# Tolerances, relative to each term and to the step's total loss. The first step from the stored
# state matches to 1e-7; later steps carry the rounding of another summation order (and of another
# CPU's vector width) through Adam, which normalises tiny gradients. Measured worst cases: sample bag
# 3.3e-5 (shipped networks); tiny rig 4.3e-3 on the machine that recorded it and, on session 15's
# machine, 4.4 % of its small pose-consistency translation term in stage 4 (0.117 against 0.122 of a
# total above 1) and 4e-4 of the left camera's extrinsics: untrained random-texture nets whose
# stage-2 ego-motion amplifies it. A wrong term is off by far more. Session 19's machine (another
# AMD EPYC) ended the sample bag's back_left 1.9e-4 m off in t_y, with this session's code and with
# the code of 991296e alike (the same value to the last digit): the CPU's, not a change's.
REL_SAMPLE_BAG, REL_TINY = 2e-4, 2e-2
ATOL_E_SAMPLE_BAG, ATOL_E_TINY = 5e-4, 2e-3


def _compare(got: dict, want: dict, rel: float, atol_E: float) -> None:
    assert [s['stage'] for s in got['steps']] == [s['stage'] for s in want['steps']]
    for i, (g, w) in enumerate(zip(got['steps'], want['steps'], strict=True)):
        assert g['losses'].keys() == w['losses'].keys()
        tol = rel if i else 1e-6
        scale = abs(w['losses'].get('total', 0.0)) if i else 0.0
        for k, v in w['losses'].items():
            assert math.isclose(g['losses'][k], v, rel_tol=tol, abs_tol=max(tol * scale, 1e-9)), \
                f'step {i} ({w["stage"]}) {k}: {g["losses"][k]} against {v}'
    for name, E in want['extrinsics'].items():
        np.testing.assert_allclose(got['extrinsics'][name], E, rtol=0, atol=atol_E, err_msg=name)


def test_tiny_rig_all_four_stages_match_the_stored_losses():
    _compare(tiny_run(), json.loads(REFERENCE.read_text())['tiny'], REL_TINY, ATOL_E_TINY)


def test_sample_bag_from_the_shipped_networks_matches_the_stored_losses():
    _compare(sample_bag_run(), json.loads(REFERENCE.read_text())['sample_bag'], REL_SAMPLE_BAG, ATOL_E_SAMPLE_BAG)
