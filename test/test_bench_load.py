"""`sesc bench load` smoke check: a separate publisher process (best-effort QoS, as camera drivers
publish) at a light load, and the node in this process keeps up while it trains."""

from pathlib import Path

from sesc_ros.bench.load import bench_load

ROOT = Path(__file__).resolve().parents[1]


def test_light_load_loses_nothing_and_trains(tmp_path):
    overrides = ['model.encoder_channels=[8,8,8,8,8]', 'model.decoder_channels=[8,8,8,8,8]', 'model.scales=1',
                 'train.init_checkpoint=', 'node.min_samples=5', f'node.save_dir={tmp_path}',
                 'train.checkpoint_every=0', 'train.stages.monodepth.steps=100000']
    result = bench_load(str(ROOT / 'config' / 'stereo.yaml'), overrides,
                        {'rate_hz': 10.0, 'seconds': 4.0, 'width': 384, 'height': 128, 'odom_rate_hz': 100.0})
    assert result['cameras'] == 2 and result['images_sent'] == 80
    assert result['images_lost'] == 0 and result['odometry_lost'] == 0, result
    assert result['samples'] >= 30 and result['trainer_error'] is None and result['trainer_steps_per_s'] > 0
    assert result['buffer_peak_mb'] <= result['buffer_ceiling_mb']
    assert result['callback_ms_p50'] is not None and result['callback_ms_p50'] < 20.0
