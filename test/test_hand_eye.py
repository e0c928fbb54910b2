"""Hand-eye placement of a camera without a translation start (method/hand_eye.py) and the
tracked-corner directions it reads (method/feature_motion.py)."""

import numpy as np
import pytest

from sesc_ros.method.feature_motion import FeatureMotions, pair_direction
from sesc_ros.method.hand_eye import pair_rotations, solve_rig
from sesc_ros.transforms import rotation_matrix

DOWN = np.array([0.0, 1.0, 0.0])  # the reference's turn axis (an upright forward camera)


def _drive(rng, samples: int, max_yaw: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Reference motions ``T_{ref@k <- ref@t}`` (k = t-1, t+1) of a car driving forward about
    1 m per frame on an arc turning up to ``max_yaw`` rad per frame: R (M, 2, 3, 3), t (M, 2, 3)
    and the distances (M, 2)."""
    turn = rng.uniform(-max_yaw, max_yaw, size=(samples, 2)) * np.array([-1.0, 1.0])
    d = rng.uniform(0.8, 1.2, size=(samples, 2))
    R_w = np.stack([[rotation_matrix(DOWN * a) for a in row] for row in turn])     # world <- ref@k
    p = np.stack([np.sin(turn / 2), np.zeros_like(turn), np.cos(turn / 2)], -1) * d[..., None]
    p[:, 0] *= -1.0                                                          # t-1 lies behind
    R = R_w.transpose(0, 1, 3, 2)
    return R, -(R @ p[..., None])[..., 0], d


def _rig_motions(rng, X: np.ndarray, R_ref: np.ndarray, t_ref: np.ndarray, noise_deg: float) -> FeatureMotions:
    """Both cameras' exact motions ``P_c = X P_ref X^-1``, directions only, with noise."""
    M = R_ref.shape[0]
    R = np.zeros((M, 2, 2, 3, 3))
    u = np.zeros((M, 2, 2, 3))
    for c, T in enumerate((np.eye(4), X)):
        Rx, tx = T[:3, :3], T[:3, 3]
        R[:, c] = Rx @ R_ref @ Rx.T
        t = (np.eye(3) - R[:, c]) @ tx + (Rx @ t_ref[..., None])[..., 0]
        t += np.linalg.norm(t, axis=-1, keepdims=True) * rng.normal(scale=np.radians(noise_deg), size=t.shape)
        u[:, c] = t / np.linalg.norm(t, axis=-1, keepdims=True)
    return FeatureMotions(R, u, np.ones((M, 2, 2), dtype=bool))


def _camera(yaw_deg: float, centre: np.ndarray) -> np.ndarray:
    """T_{cam <- ref} of a camera turned ``yaw_deg`` about the down axis, centred at ``centre``."""
    X = np.eye(4)
    X[:3, :3] = rotation_matrix(DOWN * np.radians(yaw_deg))
    X[:3, 3] = -X[:3, :3] @ centre
    return X


def test_a_rear_camera_is_placed_along_the_direction_of_travel_by_the_turns():
    """A camera 2.5 m behind the reference, facing back-left, from zero translation and a rotation
    1 deg off (what stage 2 leaves): the turns give its distance along the reference's axis of
    travel; the height (the turn axis) stays at the start, as nothing observes it."""
    rng = np.random.default_rng(0)
    centre = np.array([-0.8, 0.1, -2.5])
    X = _camera(128.0, centre)
    R_ref, t_ref, dist = _drive(rng, 200, 0.05)
    motions = _rig_motions(rng, X, R_ref, t_ref, noise_deg=0.5)
    R_X = np.stack([np.eye(3), rotation_matrix(np.radians(1.0) * np.array([0.6, 0.0, 0.8])) @ X[:3, :3]])
    fit = solve_rig(R_X, np.zeros((2, 3)), motions, dist, 0, [1])[1]
    c = fit.centre(R_X[1])
    assert abs(c[2] - centre[2]) < 0.1, c
    assert abs(c[1]) < 0.01, c                              # the turn axis: held at the start
    assert fit.centre_std_m[2] < 0.1 < fit.centre_std_m[1]  # and its uncertainty says which is which


def test_without_turns_nothing_is_placed():
    """Straight driving says nothing about a lever arm: every direction stays at the start."""
    rng = np.random.default_rng(1)
    X = _camera(180.0, np.array([0.0, 0.0, -2.9]))
    R_ref, t_ref, dist = _drive(rng, 200, 1e-6)
    motions = _rig_motions(rng, X, R_ref, t_ref, noise_deg=0.5)
    start = np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.2]])
    fit = solve_rig(np.stack([np.eye(3), X[:3, :3]]), start, motions, dist, 0, [1])[1]
    assert fit.held.shape[1] == 3
    assert np.allclose(fit.translation, start[1], atol=1e-3), fit.translation


def test_pair_rotations_turn_the_reference_turn_into_each_camera():
    """A camera facing backward sees the reference's turn about its own (flipped) axes."""
    R_X = np.stack([np.eye(3), rotation_matrix(DOWN * np.pi)])
    R = pair_rotations(R_X, DOWN, np.array([[-0.1, 0.2]]))
    assert np.allclose(R[0, 0, 1], rotation_matrix(DOWN * 0.2))
    assert np.allclose(R[0, 1, 1], R_X[1] @ rotation_matrix(DOWN * 0.2) @ R_X[1].T)
    # a turn about the axis itself survives the camera's half turn about it
    assert np.allclose(R[0, 1, 0], rotation_matrix(DOWN * -0.1), atol=1e-12)


@pytest.mark.parametrize('camera', [0, 1])
def test_tracked_corners_give_each_cameras_direction_of_travel(stereo_truth, camera):
    """On the simulator's images at 192 x 64, with the true rotation: the direction of travel
    within 2 deg (median) of the simulator's."""
    images = stereo_truth.batch.images.cpu().numpy()       # (B, N, 3, 3, H, W) in [0, 1]
    K = stereo_truth.batch.K.cpu().numpy()
    P = stereo_truth.true_motion.double().cpu().numpy()
    rng = np.random.default_rng(0)
    errors = []
    for b in range(images.shape[0]):
        frames = (images[b, camera].transpose(0, 2, 3, 1) * 255).round().astype(np.uint8)
        for j, k in enumerate((0, 2)):
            m = pair_direction(frames[1], frames[k], K[b, camera], P[b, camera, j, :3, :3], rng)
            if m is None:
                continue
            u = P[b, camera, j, :3, 3] / np.linalg.norm(P[b, camera, j, :3, 3])
            errors.append(np.degrees(np.arccos(np.clip(u @ m.t, -1, 1))))
    assert len(errors) > images.shape[0]  # most pairs give a direction
    assert np.median(errors) < 2.0, np.median(errors)


REAR_RIG = """name: front_back
reference: front
cameras:
  - {name: front, width: 160, height: 96, hfov_deg: 70.0, mount: {x: 1.60, y: 0.0, z: 1.55, pitch_deg: 1.0}}
  - {name: back, width: 160, height: 96, hfov_deg: 70.0, mount: {x: -1.30, y: 0.05, z: 1.60, yaw_deg: 180.0}}
"""


def test_the_trainer_places_a_rear_camera_from_zero_after_stage_2(tmp_path):
    """A rig whose two cameras never overlap, started at zero translation from no prior: after
    stage 2 the back camera sits along the direction of travel where the turns put it, 2.9 m
    behind the front one; the report says where its start came from."""
    from sesc_ros.calibrate import ground_truth_for, ingest_bag
    from sesc_ros.config import config_from_dict
    from sesc_ros.method.trainer import Trainer
    from sesc_ros.outputs.groundtruth import read_ground_truth
    from sesc_ros.sim.simulate import SimConfig, simulate

    rig = tmp_path / 'front_back.yaml'
    rig.write_text(REAR_RIG)
    drive = simulate(SimConfig(rig=str(rig), seconds=6.0, seed=4, workers=1), tmp_path / 'drive', progress=False)
    cams = [{'name': n, 'image_topic': f'/cameras/{n}/image_raw/compressed', 'info_topic': f'/cameras/{n}/camera_info',
             'frame_id': f'cam_{n}', 'backward': n == 'back'} for n in ('front', 'back')]
    cfg = config_from_dict({'reference': 'front', 'cameras': cams, 'model': {'height': 96, 'width': 160},
                            'ingest': {'use_prior': False},
                            'train': {'threads': 2, 'init_checkpoint': 'checkpoints/stage1_ddad6_96x160.pt',
                                      'skip_stages': ['extrinsics', 'end_to_end', 'polish'], 'checkpoint_every': 0,
                                      'uncertainty_samples': 0,
                                      'stages': {'monodepth': {'steps': 1}, 'rotation': {'steps': 60}}}})
    ing = ingest_bag(drive, cfg, progress=False)
    gt = ground_truth_for(read_ground_truth(drive / 'ground_truth.yaml'), ing.cams).extrinsics()
    tr = Trainer(ing.cfg, ['front', 'back'], ing.samples)
    assert tr.unplaced == ['back']
    tr.run()
    X = tr.rig.as_numpy()['back']
    centre, true = -X[:3, :3].T @ X[:3, 3], -gt['back'][:3, :3].T @ gt['back'][:3, 3]
    print('centre', np.round(centre, 3), 'true', np.round(true, 3), tr.hand_eye)
    assert abs(centre[2] - true[2]) < 0.5, (centre, true)
    assert tr.translation_starts()['back'].startswith('hand-eye')
    # from here on the velocity scaling follows the estimate (train.levers_from_estimate): the back
    # camera's lever arm is its estimated centre, and the pose-consistency translation term is on
    assert tr.lever_frame is not None and tr.model.pose_trans_weight == cfg.train.pose_trans_weight
    lever = tr.model.levers[1].numpy()
    assert abs(lever[0] - centre[2]) < 0.1 and 'velocity_scaling' in tr.translation_starts()


def test_a_rank_without_samples_still_joins_the_others():
    """In a torchrun job every rank gathers the others' rows, one that holds no moving sample too
    (else the others wait for it forever); alone it places nothing."""
    from sesc_ros.method.hand_eye import fit_from_samples

    calls = []

    def gather(x):
        calls.append(tuple(x.shape))
        return x

    fits = fit_from_samples([], np.tile(np.eye(3), (2, 1, 1)), np.zeros((2, 3)), DOWN, 0, [1], gather=gather)
    assert fits == {} and len(calls) == 4 and all(shape[0] == 0 for shape in calls)
