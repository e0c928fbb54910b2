"""The same losses and extrinsics to the last bit on a fixed seed as the stored reference.

The reference (test/data/fixed_seed_reference.json) was recorded with ``python test/fixed_seed.py
--write`` before the package layout moved (issue 12): a refactor that changes no arithmetic passes.
"""

import json

from fixed_seed import REFERENCE, sample_bag_run, tiny_run


def _compare(got: dict, want: dict) -> None:
    assert [s['stage'] for s in got['steps']] == [s['stage'] for s in want['steps']]
    for i, (g, w) in enumerate(zip(got['steps'], want['steps'], strict=True)):
        assert g['losses'] == w['losses'], f'step {i} ({w["stage"]}): {g["losses"]} != {w["losses"]}'
    assert got['extrinsics'] == want['extrinsics']


def test_tiny_rig_all_four_stages_match_the_stored_losses():
    _compare(tiny_run(), json.loads(REFERENCE.read_text())['tiny'])


def test_sample_bag_from_the_shipped_networks_matches_the_stored_losses():
    _compare(sample_bag_run(), json.loads(REFERENCE.read_text())['sample_bag'])
