"""From zero translation (no /tf_static, no positions) a stereo pair's baseline is recovered:
the CI-sized version of the no-prior benchmark in docs/benchmarks.md."""

import numpy as np
import pytest
from conftest import ROOT

from sesc_ros.calibrate import ground_truth_for, ingest_bag
from sesc_ros.config import load_config
from sesc_ros.method.trainer import Trainer
from sesc_ros.outputs.groundtruth import read_ground_truth
from sesc_ros.sim.simulate import SimConfig, simulate

STEPS = 300  # stage 3 at the travel rate: 0.54 m needs ~60 of them; at 200 the baseline ended 5.2 % long
# The baseline follows the fine-tuned depth's scale. After 100 fine-tune steps that scale still
# moved with float rounding alone: the same run ended at 0.557 m or 0.501 m with the photometric
# error computed two ways that agree to 2e-6 (session 17). After 300 it ended at 0.536 / 0.530 m.
# Session 20 fixed the simulator's mip levels, which renders this drive anew: on the 4 s drive 300
# fine-tune steps then left 0.508 m (450 stage-3 steps 0.495 m: the scale, not the travel), 600 left
# 0.514 m; the 6 s drive with 600 steps ended at 0.553 m.
FINETUNE = 600


@pytest.fixture(scope='module')
def drive(tmp_path_factory):
    out = tmp_path_factory.mktemp('np') / 'stereo'
    return simulate(SimConfig(rig='stereo', seconds=6.0, seed=5, workers=1), out, progress=False)


def test_a_stereo_baseline_is_recovered_from_zero_translation(drive):
    """A 6 s drive, the shipped networks fine-tuned for 600 steps, 300 steps of stage 3: measured
    0.553 m for the true 0.540 (session 20; the 4 s drive at 300 steps read 0.530 m before the
    simulator's fix)."""
    cfg = load_config(str(ROOT / 'config' / 'stereo.yaml'),
                      ['ingest.use_prior=false', 'train.threads=2', 'train.skip_stages=[end_to_end,polish]',
                       f'train.stages.monodepth.steps={FINETUNE}', 'train.stages.rotation.steps=50',
                       f'train.stages.extrinsics.steps={STEPS}', 'train.checkpoint_every=0'])
    ing = ingest_bag(drive, cfg, progress=False)
    gt = ground_truth_for(read_ground_truth(drive / 'ground_truth.yaml'), ing.cams).extrinsics()
    names = [c.name for c in ing.cfg.cameras]
    tr = Trainer(ing.cfg, names, ing.samples)
    assert tr.unplaced == ['right'] and np.allclose(tr.rig.as_numpy()['right'][:3, 3], 0.0)
    tr.run()
    t, t_true = tr.rig.as_numpy()['right'][:3, 3], gt['right'][:3, 3]
    baseline, true = np.linalg.norm(t), np.linalg.norm(t_true)
    print(f'baseline {baseline:.4f} m (true {true:.4f}), t {np.round(t, 4)}')
    assert abs(baseline - true) < 0.05 * true, (baseline, true, t, t_true)
