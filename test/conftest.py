"""Test harness: DDS on loopback only, the venv as ament prefix, small torch thread pool."""

import os
import sys
from pathlib import Path

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('AMENT_PREFIX_PATH', sys.prefix)

ROOT = Path(__file__).resolve().parents[1]
SHARED_DATA = ROOT.parent / 'shared' / 'data'
SESC = str(Path(sys.prefix) / 'bin' / 'sesc')  # the installed console script


def dummy_sample(n_cams: int, height: int = 64, width: int = 64, seed: int = 0):
    """A random-texture rig sample (for code paths where the content does not matter)."""
    import numpy as np

    from sesc_ros.sample import Sample

    rng = np.random.default_rng(seed)
    K = np.array([[40.0, 0, (width - 1) / 2], [0, 40.0, (height - 1) / 2], [0, 0, 1]])
    return Sample(rng.integers(0, 255, (n_cams, 3, height, width, 3), dtype=np.uint8),
                  np.repeat(K[None], n_cams, 0), np.full((n_cams, 2), 0.9), 0, 9.0, 0.1)


import pytest  # noqa: E402


@pytest.fixture
def tiny_config():
    """A Config with a very small model, for fast trainer tests."""
    from sesc_ros.config import config_from_dict

    def make(cameras, train=None, model=None):
        m = {'height': 64, 'width': 64, 'encoder_channels': [8, 8, 8, 8, 8], 'encoder_blocks': [1, 1, 1, 1],
             'decoder_channels': [8, 8, 8, 8, 8], 'scales': 1}
        m.update(model or {})
        return config_from_dict({'cameras': cameras, 'model': m, 'train': {'threads': 1, **(train or {})}})

    return make

@pytest.fixture(scope='session')
def stereo_truth(tmp_path_factory):
    """A 2 s simulated stereo drive at 192 x 64 with the simulator's depth and ego-motion
    (bench.scale.simulated_truth: a trainer, its batch of every frame, the true depth and motion)."""
    from sesc_ros.bench.scale import simulated_truth
    from sesc_ros.config import config_from_dict
    from sesc_ros.sim.simulate import SimConfig, simulate

    cfg = SimConfig(rig='stereo', width=192, height=64, seconds=2.0, seed=3, workers=1, depth=True)
    drive = simulate(cfg, tmp_path_factory.mktemp('stereo_truth') / 'drive', progress=False)
    return simulated_truth(str(drive), config_from_dict({'model': {'height': 64, 'width': 192}}), every=1)


def true_chunks(truth, chunk: int = 4):
    """The drive's batch in chunks of ``chunk`` samples, each with the true depth and ego-motion as
    the networks' frozen outputs."""
    from sesc_ros.method.model import Forward

    batch, B = truth.batch, truth.batch.size[0]
    return [(batch.select(list(range(a, min(a + chunk, B)))),
             Forward([truth.true_depth[a:a + chunk].flatten(0, 1)], truth.true_motion[a:a + chunk]))
            for a in range(0, B, chunk)]


# one intra-op thread: tests never oversubscribe the 2 CI cores (subprocess tests run beside them)
import torch  # noqa: E402

torch.set_num_threads(1)
