"""Every shipped configuration loads, and each simulator rig with a calibration config of its name
(config/sim_rigs/X.yaml, config/X.yaml) names the same cameras and reference: a user's first run
with either must not fail on the files we ship."""

import pytest
from conftest import ROOT

from sesc_ros.config import load_config
from sesc_ros.sim.rigs import load_rig

CONFIGS = sorted((ROOT / 'config').glob('*.yaml'))
RIGS = sorted((ROOT / 'config' / 'sim_rigs').glob('*.yaml'))


@pytest.mark.parametrize('path', CONFIGS, ids=lambda p: p.name)
def test_every_shipped_config_loads(path):
    cfg = load_config(str(path))
    names = [c.name for c in cfg.cameras]
    assert len(set(names)) == len(names)
    for c in cfg.cameras:
        assert set(c.neighbors) <= set(names) - {c.name}, (c.name, c.neighbors)


@pytest.mark.parametrize('path', RIGS, ids=lambda p: p.name)
def test_every_simulator_rig_loads_and_matches_its_config(path):
    rig = load_rig(str(path))
    assert rig.cameras
    config = ROOT / 'config' / path.name
    if config.exists():
        cfg = load_config(str(config))
        assert [c.name for c in cfg.cameras] == [c.name for c in rig.cameras]
        assert cfg.reference_name == rig.reference
