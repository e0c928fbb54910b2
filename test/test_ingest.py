"""Ingest: decoding, storage formats, motion gating, and clear errors or counted skips on bad input."""

import math

import cv2
import numpy as np
import pytest
from bagtools import START, drive_messages, write_bag

from sesc_ros.config import load_config
from sesc_ros.ingest import bag_messages as bm
from sesc_ros.ingest.bag_source import BagError, open_bag, replay, resolve_cameras
from sesc_ros.ingest.decode import ImagePreparer, decode_camera_info, decode_compressed, decode_image
from sesc_ros.ingest.pipeline import IngestPipeline
from sesc_ros.outputs.groundtruth import read_ground_truth
from sesc_ros.sim.simulate import SimConfig, simulate

RNG = np.random.default_rng(1)
RGB = RNG.integers(0, 255, (5, 7, 3), dtype=np.uint8)


@pytest.mark.parametrize('encoding', ['rgb8', 'bgr8', 'rgba8', 'bgra8', 'mono8', 'mono16'])
def test_every_raw_encoding_decodes_to_the_right_pixels(encoding):
    msg = bm.image_msg(RGB, 1, 'f', encoding)
    out = decode_image(msg)
    if encoding.startswith('mono'):
        gray = cv2.cvtColor(RGB, cv2.COLOR_RGB2GRAY)
        assert np.array_equal(out, np.repeat(gray[..., None], 3, 2))
    else:
        assert np.array_equal(out, RGB)


def test_padded_rows_and_compressed_formats_decode():
    msg = bm.image_msg(RGB, 1, 'f', 'rgb8')
    padded = np.zeros((5, 7 * 3 + 3), np.uint8)
    padded[:, :21] = RGB.reshape(5, 21)
    msg.step, msg.data = 24, padded.reshape(-1)
    assert np.array_equal(decode_image(msg), RGB)
    png = bm.compressed_image_msg(RGB, 1, 'f', fmt='png')
    assert np.array_equal(decode_compressed(png), RGB)
    ramp = np.linspace(0, 1, 32)
    smooth = np.stack([200 + 40 * ramp[None, :].repeat(32, 0), 90 + 60 * ramp[:, None].repeat(32, 1),
                       np.full((32, 32), 30.0)], -1).astype(np.uint8)  # red-dominant: channel order shows
    jpg = bm.compressed_image_msg(smooth, 1, 'f', fmt='jpeg', quality=98)
    decoded = decode_compressed(jpg).astype(int)
    assert np.abs(decoded - smooth).mean() < 3.0
    assert np.abs(decoded[..., ::-1] - smooth).mean() > 50


@pytest.mark.parametrize('D', [None, [-0.2, 0.05, 0.001, -0.001, 0.0]])
def test_reduced_jpeg_decode_matches_a_full_decode(D):
    """A 640x384 JPEG for 160x96 training decodes at 1/4 (DCT scaling) with the same result as a full
    decode + undistortion + resize, up to JPEG rounding; K is the same either way."""
    from skimage import data as skdata

    rgb = cv2.resize(skdata.astronaut(), (640, 384), interpolation=cv2.INTER_AREA)
    K = np.array([[500.0, 0, 320], [0, 500, 192], [0, 0, 1]])
    intr = decode_camera_info(bm.camera_info_msg(K, 640, 384, 1, 'f', D))
    prep = ImagePreparer(intr, 160, 96)
    assert prep.reduce == 4
    msg = bm.compressed_image_msg(rgb, 1, 'f', quality=95)
    fast = prep.from_message(msg, compressed=True).astype(float)
    full = prep(decode_compressed(msg)).astype(float)
    assert fast.shape == full.shape == (96, 160, 3)
    # geometrically aligned to a hundredth of a pixel; intensities differ by resampling blur only
    (dx, dy), _ = cv2.phaseCorrelate(fast.mean(-1), full.mean(-1))
    assert math.hypot(dx, dy) < 0.05
    assert np.abs(fast - full)[4:-4, 4:-4].mean() < (1.0 if D is None else 4.0)
    assert np.abs(fast - prep(rgb[::-1]).astype(float)).mean() > 20  # the comparison can fail
    assert np.allclose(prep.K, ImagePreparer(intr, 160, 96).K)
    assert np.allclose(prep.K[:2, :2], K[:2, :2] / 4) and prep.K[0, 2] == pytest.approx(79.5 + 0.125)
    assert ImagePreparer(intr, 640, 480).reduce == 1  # training larger than the source: plain decode + resize


def test_a_second_resolution_keeps_frame_t_at_it_and_trains_on_the_exact_area_mean():
    """train.stages.polish.resolution 2: the preparer gives 2x images with the training K, and the
    pipeline's samples hold their frames at 2x and at the f x f mean (as the model pools)."""
    from skimage import data as skdata

    from sesc_ros.config import config_from_dict
    from sesc_ros.method.curriculum import hires_factor

    rgb = cv2.resize(skdata.astronaut(), (640, 384), interpolation=cv2.INTER_AREA)
    intr = decode_camera_info(bm.camera_info_msg(np.array([[500.0, 0, 320], [0, 500, 192], [0, 0, 1]]), 640, 384,
                                                 1, 'f', None))
    prep = ImagePreparer(intr, 160, 96, hires=2)
    assert prep(rgb).shape == (192, 320, 3) and np.allclose(prep.K, ImagePreparer(intr, 160, 96).K)
    got = []
    pipe = IngestPipeline(['a', 'b'], 'a', load_config().ingest, got.append, {'a': np.eye(3), 'b': np.eye(3)}, hires=2)
    frames = [np.roll(prep(rgb), 7 * i, axis=1) for i in range(4)]
    for i, img in enumerate(frames):
        pipe.add_image('a', START + i * 10**8, img)
        pipe.add_image('b', START + i * 10**8, img[::-1].copy())
    for j in range(40):
        pipe.add_velocity(START - 10**8 + j * 2 * 10**7, 5.0, 0.0)
    pipe.finish()
    assert got
    s = got[0]
    assert s.images.shape == (2, 3, 96, 160, 3) and s.hires.shape == (2, 3, 192, 320, 3)
    assert np.array_equal(s.hires[0, 1], frames[1]) and np.array_equal(s.hires[1, 1], frames[1][::-1])
    assert np.array_equal(s.hires[0, 0], frames[0]) and np.array_equal(s.hires[0, 2], frames[2])
    pooled = frames[1].reshape(96, 2, 160, 2, 3).astype(float).mean((1, 3))
    assert np.abs(s.images[0, 1].astype(float) - pooled).max() <= 0.5 + 1e-9
    assert s.nbytes > s.images.nbytes + s.hires.nbytes - 1
    # a camera keeps no more than its own images hold: a second resolution above them is not made up
    def camera(w: int, h: int):
        return decode_camera_info(bm.camera_info_msg(np.array([[w, 0, w / 2], [0, w, h / 2], [0, 0, 1.0]]), w, h,
                                                     1, 'f', None))

    assert ImagePreparer(camera(160, 96), 160, 96, hires=2).hires == 1 and prep.hires == 2
    assert ImagePreparer(camera(480, 288), 160, 96, hires=4).hires == 2  # 3x: it holds 2x, not 4x
    assert ImagePreparer(camera(640, 190), 160, 96, hires=2).hires == 1  # wide enough, two rows short
    # which resolution ingest keeps follows the curriculum
    cams = [{'name': 'a'}, {'name': 'b'}]
    assert hires_factor(config_from_dict({'cameras': cams}).train) == 1
    polish = {'polish': {'steps': 10, 'resolution': 2}}
    assert hires_factor(config_from_dict({'cameras': cams, 'train': {'stages': polish}}).train) == 2


def _two_camera_samples(factors: dict[str, int], hires: int) -> list:
    """Samples of cameras a / b whose images arrive at ``factors`` x 16x8 (their preparers' own
    multiples), through a pipeline that asks for ``hires``."""
    got = []
    pipe = IngestPipeline(['a', 'b'], 'a', load_config().ingest, got.append, hires=hires)
    for n, f in factors.items():
        pipe.set_intrinsics(n, np.eye(3), f)
    frames = {n: [RNG.integers(0, 255, (8 * f, 16 * f, 3), dtype=np.uint8) for _ in range(4)]
              for n, f in factors.items()}
    for i in range(4):
        for n in factors:
            pipe.add_image(n, START + i * 10**8, frames[n][i])
    for j in range(40):
        pipe.add_velocity(START - 10**8 + j * 2 * 10**7, 5.0, 0.0)
    pipe.finish()
    assert got
    return got


def test_a_rig_frame_keeps_the_second_resolution_that_every_camera_holds():
    """A camera whose own images are smaller than the asked-for multiple arrives at its own
    (ImagePreparer.hires): the samples hold every camera at the training size, and a second
    resolution only at the largest multiple that every camera reaches."""
    s = _two_camera_samples({'a': 2, 'b': 1}, hires=2)[0]
    assert s.images.shape == (2, 3, 8, 16, 3) and s.hires is None and s.hires_factor == 1
    s = _two_camera_samples({'a': 4, 'b': 2}, hires=4)[0]
    assert s.images.shape == (2, 3, 8, 16, 3) and s.hires.shape == (2, 3, 16, 32, 3) and s.hires_factor == 2
    s = _two_camera_samples({'a': 2, 'b': 2}, hires=2)[0]
    assert s.hires.shape == (2, 3, 16, 32, 3) and s.hires_factor == 2


def _samples(path, cfg=None):
    cfg = cfg or load_config()
    out = []
    with open_bag(path) as reader:
        cams = resolve_cameras(reader, cfg)
        stats = replay(reader, cfg, cams, out.append)
    return out, stats


def test_sqlite3_and_mcap_give_identical_samples(tmp_path):
    base = dict(rig='stereo', seconds=0.6, workers=1, compressed=False)
    a = simulate(SimConfig(**base, storage='mcap'), tmp_path / 'a', progress=False)
    b = simulate(SimConfig(**base, storage='sqlite3'), tmp_path / 'b', progress=False)
    assert any(p.suffix == '.db3' for p in b.iterdir())
    cfg = load_config(None, ['model.height=64', 'model.width=192'])
    sa, _ = _samples(a, cfg)
    sb, _ = _samples(b, cfg)
    assert len(sa) == len(sb) > 0
    for x, y in zip(sa, sb, strict=True):
        assert np.array_equal(x.images, y.images) and np.array_equal(x.dist, y.dist) and x.stamp_ns == y.stamp_ns


def test_stop_is_gated_and_counted(tmp_path):
    bag = write_bag(tmp_path / 'stop', drive_messages(12, speed=lambda f: 0.0 if 4 <= f <= 8 else 8.0))
    cfg = load_config(None, ['model.height=64', 'model.width=64'])
    samples, stats = _samples(bag, cfg)
    assert stats.dropped['stopped'] >= 3
    assert len(samples) + stats.dropped['stopped'] == stats.rig_frames - 2
    assert all(abs(s.speed) >= cfg.ingest.min_speed for s in samples)
    # distance travelled comes from the velocity integrated over the actual stamps
    assert samples[0].dist[0, 1] == pytest.approx(0.8, rel=1e-6)


def test_missing_topic_lists_what_the_bag_holds(tmp_path):
    bag = write_bag(tmp_path / 'b', drive_messages(3))
    cfg = load_config(None, ['model.height=64', 'model.width=64', 'odometry_topic=/wheel_odom'])
    with pytest.raises(BagError, match='odometry_topic') as err, open_bag(bag) as reader:
        resolve_cameras(reader, cfg)
    assert '/odom' in str(err.value) and 'nav_msgs/msg/Odometry' in str(err.value)


def test_unusable_bags_give_clear_errors(tmp_path):
    """(Damaged but readable bags are recovered: test_bag_recovery.py.)"""
    bag = simulate(SimConfig(rig='stereo', seconds=0.5, workers=1), tmp_path / 'ok', progress=False)
    mcap = next(bag.glob('*.mcap'))
    mcap.write_bytes(mcap.read_bytes()[:30])  # the recorder died before the first message
    cfg = load_config(None, ['model.height=64', 'model.width=192'])
    with pytest.raises(BagError, match='no complete message'):
        _samples(bag, cfg)
    junk = tmp_path / 'junk.mcap'
    junk.write_bytes(b'not a bag at all' * 10)
    with pytest.raises(BagError, match='cannot open'):
        _samples(junk, cfg)
    with pytest.raises(BagError, match='does not exist'):
        _samples(tmp_path / 'nope', cfg)


def test_size_mismatch_nan_speed_duplicates_and_out_of_order_are_counted(tmp_path):
    cfg = load_config(None, ['model.height=64', 'model.width=64'])
    # camera_info says 80x64 but the images are 64x64
    bag = write_bag(tmp_path / 'size', drive_messages(4, info_size=(80, 64)))
    samples, stats = _samples(bag, cfg)
    assert not samples and stats.dropped['size_mismatch'] == 8
    bag = write_bag(tmp_path / 'nan', drive_messages(6, speed=lambda f: math.nan if f > 2 else 8.0))
    samples, stats = _samples(bag, cfg)
    assert stats.dropped['bad_velocity'] > 0
    assert all(np.isfinite(s.dist).all() for s in samples)
    # duplicate and out-of-order stamps (camera b repeats frame 2's stamp, then goes back in time)
    order = {0: 0, 1: 1, 2: 2, 3: 2, 4: 1, 5: 5, 6: 6, 7: 7}
    stamps = lambda i, c: START + (order[i] if c == 'b' else i) * 10**8  # noqa: E731
    bag = write_bag(tmp_path / 'dup', drive_messages(8, stamp=stamps))
    samples, stats = _samples(bag, cfg)
    assert stats.dropped['duplicate'] + stats.dropped['out_of_order'] >= 2
    assert all(np.all(np.diff([s.stamp_ns for s in samples]) > 0) for _ in [0])


def test_pipeline_waits_for_velocity_and_counts_unmatched():
    got = []
    pipe = IngestPipeline(['a', 'b'], 'a', load_config().ingest, got.append,
                          {'a': np.eye(3), 'b': np.eye(3)})
    img = np.zeros((4, 4, 3), np.uint8)
    for i in range(6):
        pipe.add_image('a', START + i * 10**8, img)
        if i != 1:  # camera b misses frame 1 ...
            pipe.add_image('b', START + i * 10**8 + 5_000_000, img)
        if i == 3:  # ... and sends one stray image 50 ms late (beyond the 15 ms slop)
            pipe.add_image('b', START + i * 10**8 + 50_000_000, img)
    assert pipe.stats.rig_frames == 5 and not got  # no velocity yet: triplets wait
    assert pipe.stats.dropped['unmatched'] >= 1
    for j in range(40):
        pipe.add_velocity(START - 10**8 + j * 2 * 10**7, 5.0, 0.0)
    pipe.finish()
    assert pipe.stats.rig_frames == 5
    assert pipe.stats.dropped['unmatched'] == 2  # a@1 and the stray b image
    assert len(got) + pipe.stats.dropped['gap'] == pipe.stats.rig_frames - 2
    assert got and got[-1].dist[0, 1] == pytest.approx(0.5, rel=1e-6)


@pytest.mark.parametrize('yaw_rate', [0.0, 0.3, -0.3])
def test_samples_carry_the_yaw_turned_only_when_the_odometry_gives_a_yaw_rate(yaw_rate):
    """|yaw rate| integrated between each camera's own stamps; exactly 0.0 throughout is a source that
    does not fill twist.angular.z, which must not pin the pose net's rotation to zero."""
    got = []
    pipe = IngestPipeline(['a', 'b'], 'a', load_config().ingest, got.append, {'a': np.eye(3), 'b': np.eye(3)})
    img = np.zeros((4, 4, 3), np.uint8)
    for j in range(40):
        pipe.add_velocity(START - 10**8 + j * 2 * 10**7, 5.0, yaw_rate)
    for i in range(4):
        pipe.add_image('a', START + i * 10**8, img)
        pipe.add_image('b', START + i * 10**8 + 5_000_000 * (i % 2), img)  # b's interval alternates 105 / 95 ms
    pipe.finish()
    assert got
    if yaw_rate == 0.0:
        assert all(s.turn is None for s in got)
        return
    s = got[0]  # frames 0, 1, 2
    assert s.turn == pytest.approx(np.array([[0.03, 0.03], [0.0315, 0.0285]]), rel=1e-6)


def test_samples_before_the_odometrys_first_turn_get_their_turn_once_it_turns():
    """ingest.straight_start_turns: a drive that starts straight reports a yaw rate of exactly 0.0
    until its first turn; once the odometry turns, the samples emitted before carry the angle they
    turned (zero), not None, which leaves their rotation to the pose net (a tenth of each simulated
    bench drive). Off by default (docs/benchmarks.md "Session 35")."""
    from dataclasses import replace

    got = []
    cfg = replace(load_config().ingest, straight_start_turns=True)
    pipe = IngestPipeline(['a', 'b'], 'a', cfg, got.append, {'a': np.eye(3), 'b': np.eye(3)})
    img = np.zeros((4, 4, 3), np.uint8)
    for j in range(30):  # straight to START + 0.48 s
        pipe.add_velocity(START - 10**8 + j * 2 * 10**7, 5.0, 0.0)
    for i in range(8):
        pipe.add_image('a', START + i * 10**8, img)
        pipe.add_image('b', START + i * 10**8 + 2_000_000, img)
    assert got and all(s.turn is None for s in got)
    early = list(got)
    for j in range(30, 60):  # then a 0.3 rad/s turn
        pipe.add_velocity(START - 10**8 + j * 2 * 10**7, 5.0, 0.3)
    pipe.finish()
    assert all(s.turn is not None for s in got)
    assert np.array_equal(early[0].turn, np.zeros((2, 2)))  # frames 0-2 lie in the straight part
    assert got[-1].turn == pytest.approx(np.full((2, 2), 0.03), rel=1e-4)


def test_ros1_bag_gives_the_same_samples_as_its_rosbag2_source(tmp_path):
    from rosbags.convert import convert
    from rosbags.typesys import Stores, get_typestore

    src = simulate(SimConfig(rig='stereo', seconds=0.6, workers=1, compressed=False), tmp_path / 'r2', progress=False)
    dst = tmp_path / 'drive.bag'
    convert([src], dst, dst_storage='sqlite3', dst_version=None, compress=None, compress_mode='file',
            default_typestore=get_typestore(Stores.ROS2_JAZZY), typestore=get_typestore(Stores.ROS1_NOETIC),
            exclude_topics=[], include_topics=[], exclude_msgtypes=[], include_msgtypes=[])
    cfg = load_config(None, ['model.height=64', 'model.width=192'])
    s2, _ = _samples(src, cfg)
    s1, _ = _samples(dst, cfg)
    assert len(s1) == len(s2) > 0
    assert all(np.array_equal(a.images, b.images) and a.stamp_ns == b.stamp_ns for a, b in zip(s1, s2, strict=True))


@pytest.mark.parametrize('yaw_rate', [0.3, -0.3])
def test_each_camera_is_scaled_to_the_distance_it_travels_itself(yaw_rate):
    """In a turn a camera on the inside travels less than the vehicle, one on the outside more, one
    ahead a little more (sideways swing): the turn's lever arm, from the cameras' positions."""
    got = []
    K = {n: np.eye(3) for n in 'abc'}
    levers = {'a': np.zeros(3), 'b': np.array([0.0, 1.0, 0.0]), 'c': np.array([2.0, 0.0, 0.0])}
    pipe = IngestPipeline(['a', 'b', 'c'], 'a', load_config().ingest, got.append, K, levers=levers)
    img = np.zeros((4, 4, 3), np.uint8)
    for j in range(40):
        pipe.add_velocity(START - 10**8 + j * 2 * 10**7, 5.0, yaw_rate)
    for i in range(4):
        for n in 'abc':
            pipe.add_image(n, START + i * 10**8, img)
    pipe.finish()
    assert got
    turned = yaw_rate * 0.1  # rad per frame; positive = turning left, towards camera b
    assert got[0].dist[0] == pytest.approx([0.5, 0.5], rel=1e-6)
    assert got[0].dist[1] == pytest.approx([0.5 - turned, 0.5 - turned], rel=1e-6)
    assert got[0].dist[2] == pytest.approx([math.hypot(0.5, 2 * turned)] * 2, rel=1e-6)


def test_configured_positions_come_before_tf_static_and_are_checked(tmp_path):
    from sesc_ros.config import ConfigError, config_from_dict

    bag = simulate(SimConfig(rig='stereo', seconds=0.5, workers=1), tmp_path / 's', progress=False)
    cams = {'left': {'image_topic': '/cameras/left/image_raw/compressed', 'info_topic': '/cameras/left/camera_info'},
            'right': {'image_topic': '/cameras/right/image_raw/compressed',
                      'info_topic': '/cameras/right/camera_info'}}
    cfg = config_from_dict({'odometry_topic': '/odom', 'model': {'height': 64, 'width': 192}, 'cameras': [
        {'name': n, **c, 'position': [1.0, 0.3 * (1 - 2 * i), 1.5]} for i, (n, c) in enumerate(cams.items())]})
    with open_bag(bag) as reader:
        found = resolve_cameras(reader, cfg)
    assert found.levers['right'] == pytest.approx([1.0, -0.3, 1.5])
    assert 'cameras.<name>.position' in found.lever_note
    with pytest.raises(ConfigError, match='cameras.left.position'):
        config_from_dict({'cameras': [{'name': 'left', 'position': [1.0, 2.0]}]}).validate()


def test_bag_cameras_get_their_own_distance_from_tf_static(tmp_path):
    """Simulated ddad6 drive: the odometry's child frame is the /tf_static root, so every camera's
    scaling uses its mounting; its per-frame distances then match the true camera steps, where the
    vehicle's distance misses the side cameras' by the turn's lever arm."""
    bag = simulate(SimConfig(rig='ddad6', width=48, height=32, seconds=6.0, workers=1, seed=3,
                             speed_noise_std=0.0, stamp_jitter_ms=0.0, parked_cars=False), tmp_path / 'd',
                   progress=False)
    rows = np.loadtxt(bag / 'trajectory.csv', delimiter=',', skiprows=1)
    gt = read_ground_truth(bag / 'ground_truth.yaml')
    errors = {}
    for lever_arm in (True, False):
        cfg = load_config()
        cfg.odometry_topic = '/odom'
        cfg.ingest.lever_arm = lever_arm
        with open_bag(bag) as reader:
            cams = resolve_cameras(reader, cfg)
            samples = []
            replay(reader, cfg, cams, samples.append)
        names = [c.name for c in cams.cameras]
        assert bool(cams.levers) == lever_arm
        if lever_arm:
            for n in names:
                assert cams.levers[n] == pytest.approx(gt.camera(n).T_base_cam[:3, 3], abs=1e-6)
        err = []
        for s in samples:
            k = int(np.argmin(np.abs(rows[:, 0] - s.stamp_ns)))
            c, si = np.cos(rows[k - 1:k + 2, 3]), np.sin(rows[k - 1:k + 2, 3])
            for i, n in enumerate(names):  # camera positions in the world at frames t-1, t, t+1
                p = gt.camera(n).T_base_cam[:3, 3]
                xy = rows[k - 1:k + 2, 1:3] + np.stack([c * p[0] - si * p[1], si * p[0] + c * p[1]], 1)
                err.append(np.abs(s.dist[i] - np.linalg.norm(np.diff(xy, axis=0), axis=1)))
        errors[lever_arm] = np.concatenate(err)
    assert errors[True].max() < 1e-3 and errors[False].max() > 1e-2  # 0.1 mm vs 35 mm (seed 3)


def _trapezoid_reference(t, f, a, b):
    """The definition: trapezoids over [lo, the samples strictly inside, hi], values interpolated
    at the ends and held beyond the samples (one interval, one channel, plain numpy)."""
    lo, hi = min(a, b), max(a, b)
    ts = np.concatenate([[lo], t[(t > lo) & (t < hi)], [hi]]).astype(float)
    return float(np.trapezoid(np.interp(ts, t, f), ts)) * 1e-9


def test_velocity_integrals_of_many_intervals_match_the_trapezoid_definition():
    """The vectorised integrals (all cameras' intervals in one pass) against the definition, with
    intervals inside, across and beyond the samples, reversed, and through a reversal of v."""
    from sesc_ros.ingest.pipeline import VelocityBuffer

    rng = np.random.default_rng(0)
    buf = VelocityBuffer()
    t = np.sort(rng.choice(10**10, 400, replace=False)).astype(np.int64)
    v, w = rng.normal(2.0, 3.0, t.size), rng.normal(0.0, 0.3, t.size)  # v changes sign often
    for k in range(t.size):
        buf.add(int(t[k]), float(v[k]), float(w[k]))
    a = rng.integers(-10**9, 11 * 10**9, 64)
    b = np.where(np.arange(64) % 3 == 0, a + rng.integers(0, 5 * 10**7, 64), rng.integers(-10**9, 11 * 10**9, 64))
    ints = buf.integrals(a, b)
    for p in range(64):
        assert ints[p, 0] == pytest.approx(_abs_reference(t, v, a[p], b[p]), rel=1e-9, abs=1e-15)
        assert ints[p, 1] == pytest.approx(_trapezoid_reference(t, v, a[p], b[p]), rel=1e-9, abs=1e-15)
        assert ints[p, 4] == pytest.approx(_trapezoid_reference(t, w, a[p], b[p]), rel=1e-9, abs=1e-15)
    levers = [np.array([0.0, 1.0, 0.0]) if p % 2 else None for p in range(64)]
    dist, turn, _ = buf.travel(a, b, levers)
    assert turn == pytest.approx(np.abs(ints[:, 4]), rel=1e-12)
    odd = np.arange(64) % 2 == 1
    assert dist[~odd] == pytest.approx(ints[~odd, 0], rel=1e-12)
    # a camera 1 m to the left: forward displacement minus the yaw turned (first order)
    assert dist[odd] == pytest.approx(np.abs(ints[odd, 1] - ints[odd, 4]), rel=1e-9)


def _abs_reference(t, v, a, b):
    """|v| as the old code integrated it: the absolute value of the interpolated v at each point."""
    lo, hi = min(a, b), max(a, b)
    ts = np.concatenate([[lo], t[(t > lo) & (t < hi)], [hi]]).astype(float)
    return float(np.trapezoid(np.abs(np.interp(ts, t, v)), ts)) * 1e-9
