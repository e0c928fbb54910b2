"""sesc bench step times steps inside a stage: a stage that ends while the clock runs would add its
end-of-stage work (stage 2's overlap check, the curriculum's final uncertainty) to the step time."""

import pytest

from sesc_ros.bench.step import bench_step
from sesc_ros.config import config_from_dict
from sesc_ros.method.trainer import Trainer
from sesc_ros.sim.simulate import SimConfig, simulate


@pytest.fixture(scope='module')
def drive(tmp_path_factory):
    cfg = SimConfig(rig='stereo', width=96, height=64, seconds=1.5, seed=4, workers=1)
    return simulate(cfg, tmp_path_factory.mktemp('bench_step') / 'drive', progress=False)


def test_no_stage_ends_while_the_steps_are_timed(drive, monkeypatch):
    ended: list[str] = []
    advance = Trainer._advance

    def record(self):
        ended.append(self.stage.name)
        advance(self)

    monkeypatch.setattr(Trainer, '_advance', record)
    cfg = config_from_dict({'model': {'height': 64, 'width': 96, 'encoder_channels': [8, 8, 8, 8, 8],
                                      'encoder_blocks': [1, 1, 1, 1], 'decoder_channels': [8, 8, 8, 8, 8]},
                            'train': {'threads': 1}})
    for profile, warm in ((False, False), (True, True)):
        out = bench_step(str(drive), cfg, steps=2, profile=profile, warm=warm)
        assert ended == [], (profile, ended)
        assert all(out[s] > 0 for s in ('monodepth', 'rotation', 'extrinsics', 'end_to_end', 'polish'))
