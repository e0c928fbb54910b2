"""Bad user input gives one line naming the problem (issue 16, inputs): configs and checkpoints."""

import pytest
import torch
from conftest import dummy_sample

from sesc_ros.cli import main
from sesc_ros.config import ConfigError, load_config
from sesc_ros.method.errors import MethodError
from sesc_ros.method.trainer import Trainer

CAMS = [{'name': 'front', 'neighbors': ['left']}, {'name': 'left', 'neighbors': ['front']}]


def test_a_yaml_syntax_error_names_the_file_and_line(tmp_path, capsys):
    bad = tmp_path / 'rig.yaml'
    bad.write_text('train:\n  threads: 1\n bad: [\n')
    with pytest.raises(ConfigError, match=r'rig\.yaml:3:2: not valid YAML'):
        load_config(bad)
    assert main(['calibrate', str(tmp_path), '--config', str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and 'rig.yaml:3:2' in err[0]


@pytest.mark.parametrize('override, field', [('train.stages.extrinsics.lr_extrinsics=nan', 'lr_extrinsics'),
                                             ('ingest.min_speed=inf', 'ingest.min_speed'),
                                             ('train.spatial_weight=-0.1', 'train.spatial_weight'),
                                             ('train.window=-5', 'train.window')])
def test_non_finite_or_negative_values_are_refused_at_load_with_the_field(override, field):
    with pytest.raises(ConfigError, match=field):
        load_config('config/ddad6.yaml', [override])


class _Payload:
    def __reduce__(self):
        return (print, ('this must never run',))


def test_a_checkpoint_that_is_not_ours_is_refused_in_one_line_without_weights_only_advice(tiny_config, tmp_path,
                                                                                        capfd):
    evil = tmp_path / 'evil.pt'
    torch.save({'format': 'sesc_checkpoint/1', 'x': _Payload()}, evil)
    tr = Trainer(tiny_config(CAMS), ['front', 'left'], [dummy_sample(2)])
    for load in (tr.load_checkpoint, tr.load_networks):
        with pytest.raises(MethodError) as info:
            load(evil)
        msg = str(info.value)
        assert 'refused' in msg and 'weights_only' not in msg and '\n' not in msg
    assert 'this must never run' not in capfd.readouterr().out
    junk = tmp_path / 'junk.pt'
    junk.write_bytes(b'not a zip file at all')
    with pytest.raises(MethodError, match='not a readable checkpoint'):
        tr.load_checkpoint(junk)


def test_networks_of_another_size_say_that_they_do_not_fit(tiny_config, tmp_path):
    small = Trainer(tiny_config(CAMS), ['front', 'left'], [dummy_sample(2)])
    small.save_networks(tmp_path / 'nets.pt')
    wide = Trainer(tiny_config(CAMS, model={'encoder_channels': [8, 8, 8, 8, 16]}), ['front', 'left'],
                   [dummy_sample(2)])
    with pytest.raises(MethodError, match='does not fit this configuration'):
        wide.load_networks(tmp_path / 'nets.pt')
