"""SESC forward pass: depth and velocity-scaled ego-motion for every camera, and the loss terms."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import torch
from torch import Tensor, nn
from torch.nn import functional as F
from torch.profiler import record_function

from ..config import Config, ConfigError, resolve_data_path
from ..sample import Batch
from .capture_times import capture_motion
from .errors import MethodError
from .geometry import invert_transform, pose_vector_to_transform
from .lever_arms import lever_distances
from .losses.pose_consistency import pose_consistency_loss
from .losses.smoothness import smoothness_loss
from .losses.view_synthesis import identity_error, spatial_loss, temporal_loss
from .networks import DepthNet, PoseNet
from .rig import LearnableRig
from .turn_alignment import turn_about


def _with_length(v: Tensor, length: Tensor, eps: float = 1e-6) -> Tensor:
    """``v`` (..., 3) rescaled to ``length`` (...); ``|v|`` is not detached, so only the direction
    receives gradient."""
    return v * (length / (v.norm(dim=-1) + eps))[..., None]


def scale_translation(t: Tensor, dist: Tensor) -> Tensor:
    """Velocity scaling: keep the direction, set the length to the metric distance travelled."""
    return _with_length(t, dist)


def scale_rotation(aa: Tensor, turn: Tensor) -> Tensor:
    """Odometry scaling of an axis-angle rotation: keep the axis, set the angle to the angle turned.

    A rigid camera turns by the same angle as the vehicle, whatever its mounting; only the axis
    is left to the pose net, as the translation's direction is by velocity scaling.
    """
    return _with_length(aa, turn)


def load_mask(path: str, width: int, height: int, what: str) -> np.ndarray:
    """A mask image (non-zero = usable) at the training resolution, as float32 0 / 1."""
    img = cv2.imread(str(resolve_data_path(path)), cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise ConfigError(f'{what}: {path} is not a readable image')
    small = cv2.resize((img > 0).astype(np.float32), (width, height), interpolation=cv2.INTER_AREA) > 0.5
    if not small.any():
        raise ConfigError(f'{what}: {path} masks out every pixel')
    return small.astype(np.float32)


UNSEEN_DEPTH = 1e6  # the source depth of a pair whose source frame has none: nothing occludes there


def _down(x: Tensor, f: int) -> Tensor:
    return x if f == 1 else F.avg_pool2d(x, f)


def _down_mask(mask: Tensor | None, f: int) -> Tensor | None:
    return None if mask is None else (_down(mask, f) > 0.5).float()


def _scale_K(K: Tensor, f: float) -> Tensor:
    """Intrinsics of an image average-pooled by ``f`` (pixel centres at integer coordinates; f < 1:
    upsampled by 1 / f)."""
    if f == 1:
        return K
    K = K.clone()
    K[..., :2, :] /= f
    K[..., :2, 2] += (1.0 / f - 1.0) / 2.0
    K[..., 2, 2] = 1.0
    return K


@dataclass
class Forward:
    depth: list[Tensor] | None   # per scale (B*N, 1, h, w)
    poses: Tensor | None         # (B, N, 2, 4, 4): T_{cam@k <- cam@0} for k = -1, +1; None when not asked for
    identity: Tensor | None = None  # (B, N, 2, 1, H, W): the temporal term's identity reprojection error of
    #                                 frames t-1, t+1 (SescModel.identity_errors); None: computed in the term


class SescModel(nn.Module):
    def __init__(self, cfg: Config, rig: LearnableRig) -> None:
        super().__init__()
        self.cfg = cfg
        self.depth_net = DepthNet(cfg.model)
        self.pose_net = PoseNet(cfg.model)
        # the rotation's angle from the odometry (train.rotation_from_odometry); the trainer switches it
        # off while a stage 1 from scratch learns which way the net's rotation turns
        self.rotation_from_odometry = cfg.train.rotation_from_odometry
        # the pose-consistency translation term's weight in the photometric stages (the trainer turns it
        # off while a camera's translation start is unknown)
        self.pose_trans_weight = cfg.train.pose_trans_weight
        # (N, 3) each camera's position in the odometry frame that its velocity scaling uses instead of
        # the ingested distances (the trainer's estimate, lever_arms.py); None: the ingested distances
        self.levers: Tensor | None = None
        # Per-camera translation bias in the pose output (metres before velocity scaling). A symmetric
        # rig (front/back, left/right) otherwise sits at a saddle where the shared net predicts one
        # constant direction for every camera; the bias lets each camera learn its mean direction of
        # travel first and the shared net the per-frame residual.
        self.pose_bias = nn.Parameter(torch.zeros(len(rig.names), 3))
        # SESC(I): per-camera corrections (log fx, log fy, cx / W, cy / H) to the CameraInfo intrinsics;
        # zero is the CameraInfo, and they are used only with train.learn_intrinsics
        self.intrinsics_delta = nn.Parameter(torch.zeros(len(rig.names), 4))
        # Per-camera log depth scale on the frozen depth (Stage.learn_depth_scale, the polish): the
        # temporal term sets it at the velocity's metric scale, so the spatial term's baselines follow
        # the velocity, not a depth net a few per cent short. Used only while scale_depth is on.
        self.depth_log_scale = nn.Parameter(torch.zeros(len(rig.names)))
        self.scale_depth = False
        # (N, 3) each camera's unit turning axis (train.align_turns, set by the trainer per stage; a zero
        # row: that camera's own axis): the rotation's component along it is the odometry's signed angle
        self.turn_axes: Tensor | None = None
        self.rig = rig
        names = rig.names
        self.ref_index = names.index(rig.reference)
        by_name = {c.name: c for c in cfg.cameras}
        self.neighbors = [[names.index(n) for n in by_name[name].neighbors] if name in by_name else []
                          for name in names]
        masks = [load_mask(by_name[n].mask, cfg.model.width, cfg.model.height, f'cameras.{n}.mask')
                 if n in by_name and by_name[n].mask else None for n in names]
        self.use_masks = any(m is not None for m in masks)
        # (N, 1, H, W) usable target pixels: the photometric terms ignore the rest (ego body, glare)
        self.register_buffer('masks', torch.stack([
            torch.from_numpy(m) if m is not None else torch.ones(cfg.model.height, cfg.model.width)
            for m in masks])[:, None], persistent=False)

    def overlapping(self) -> set[str]:
        """Cameras in at least one spatial pair (as target or as source)."""
        names = self.rig.names
        return {names[c] for c, ns in enumerate(self.neighbors) if ns} | {names[n] for ns in self.neighbors for n in ns}

    def init_pose_bias(self, scale: float = 0.05) -> None:
        """Start each camera's pose bias at its expected direction of travel for forward driving:
        the reference camera's optical axis (assumed to point forward) seen through the current
        extrinsics, ``t(P[+1]) ~ -R_E z_ref``. From a prior this is the nominal direction; without
        one, zero / (pi, 0, pi) give straight ahead / straight back."""
        with torch.no_grad():
            R = self.rig.rotations()  # (N, 3, 3) R_{cam <- ref}
            self.pose_bias.copy_((-scale * R[:, :, 2]).to(self.pose_bias))

    def depth_scales(self) -> dict[str, float]:
        """Camera -> the factor the polish applies to the frozen depth (1: none learned)."""
        return {n: float(v) for n, v in zip(self.rig.names, self.depth_log_scale.detach().exp().tolist(), strict=True)}

    def _scaled_depth(self, depth: list[Tensor], B: int) -> list[Tensor]:
        """Each camera's depth rows (sample-major, B*N) times its learned scale."""
        s = self.depth_log_scale.exp().repeat(B)[:, None, None, None]
        return [d * s.to(d) for d in depth]

    def intrinsics(self, K: Tensor) -> Tensor:
        """K (B, N, 3, 3) with the learned corrections applied (unchanged without SESC(I))."""
        if not self.cfg.train.learn_intrinsics:
            return K
        d = self.intrinsics_delta.to(K)
        size = K.new_tensor([self.cfg.model.width, self.cfg.model.height])
        out = K.clone()
        out[..., 0, 0] = K[..., 0, 0] * d[:, 0].exp()
        out[..., 1, 1] = K[..., 1, 1] * d[:, 1].exp()
        out[..., :2, 2] = K[..., :2, 2] + d[:, 2:] * size
        return out

    def _pose_vectors(self, batch: Batch) -> tuple[Tensor, Tensor]:
        """The pose net's rotation vectors and translations (2 B N, 3) of ``T_{later <- earlier}`` for
        the pairs (t-1, t) then (t, t+1), rows ordered (context, sample, camera), before any scaling."""
        B, _ = batch.size
        imgs = batch.images.flatten(0, 1)  # (B*N, 3, 3, H, W)
        earlier = torch.cat([imgs[:, 0], imgs[:, 1]])
        later = torch.cat([imgs[:, 1], imgs[:, 2]])
        aa, t = self.pose_net(earlier, later)
        return aa, t + self.pose_bias.repeat(B, 1).repeat(2, 1)

    def raw_rotations(self, batch: Batch) -> Tensor:
        """The pose net's own rotation vectors (``_pose_vectors``), without the odometry's angle."""
        return self._pose_vectors(batch)[0]

    @staticmethod
    def signed_yaw(batch: Batch) -> Tensor:
        """(2 B N,) the odometry's signed yaw over each pair of ``_pose_vectors`` (``Sample.motion``), in
        its row order; needs ``batch.motion``."""
        assert batch.motion is not None
        return torch.cat([batch.motion[..., 0, 3].reshape(-1), batch.motion[..., 1, 3].reshape(-1)])

    def predict_poses(self, batch: Batch) -> Tensor:
        B, N = batch.size
        aa, t = self._pose_vectors(batch)
        measured = batch.dist
        if self.levers is not None and batch.motion is not None:  # the lever arms follow the estimate
            measured = lever_distances(batch.motion, self.levers)
        dist = torch.cat([measured[..., 0].reshape(-1), measured[..., 1].reshape(-1)])
        if self.rotation_from_odometry and batch.turn is not None:
            turn = torch.cat([batch.turn[..., 0].reshape(-1), batch.turn[..., 1].reshape(-1)])
            known = batch.has_turn[:, None].expand(B, N).reshape(-1).repeat(2)
            scaled = torch.where(known[:, None], scale_rotation(aa, turn), aa)
            if self.turn_axes is not None and batch.motion is not None:  # the odometry's sign, one axis
                axes = self.turn_axes.to(aa).repeat(2 * B, 1)
                aligned = known & (axes.norm(dim=-1) > 0)  # a zero row: that camera's own axis
                turned = turn_about(aa, axes, torch.copysign(turn, self.signed_yaw(batch)))
                scaled = torch.where(aligned[:, None], turned, scaled)
            aa = scaled
        T = pose_vector_to_transform(aa, scale_translation(t, dist))
        T_prev = invert_transform(T[:B * N])   # net(I_-1, I_0) = T_{0 <- -1}; we need T_{-1 <- 0}
        T_next = T[B * N:]
        return torch.stack([T_prev, T_next], 1).reshape(B, N, 2, 4, 4)

    def predict_depth(self, batch: Batch, net: nn.Module | None = None) -> list[Tensor]:
        """Depth of every camera's frame t, per decoder scale (B*N, 1, H, W), rows sample-major: the depth
        net (or ``net``, a copy of it such as a weight average) at the intrinsics in use."""
        net = self.depth_net if net is None else net
        return net(batch.images.flatten(0, 1)[:, 1], self.intrinsics(batch.K).flatten(0, 1)[:, 0, 0])

    def forward(self, batch: Batch, with_depth: bool = True, grad_pose: bool = True,
                grad_depth: bool = True, with_poses: bool = True) -> Forward:
        poses = None
        if with_poses:
            with torch.set_grad_enabled(grad_pose and torch.is_grad_enabled()), record_function('forward.pose_net'):
                poses = self.predict_poses(batch)
        depth = None
        if with_depth:
            with torch.set_grad_enabled(grad_depth and torch.is_grad_enabled()), record_function('forward.depth_net'):
                depth = self.predict_depth(batch)
        return Forward(depth, poses)

    def _temporal(self, imgs: Tensor, out: Forward, K: Tensor, masks: Tensor | None, scales: int) -> Tensor:
        """Temporal term of every camera at the ``scales`` finest depth scales in one batch, rows (camera, sample)."""
        B, N, _, _, H, W = imgs.shape

        def rows(x: Tensor) -> Tensor:  # (B, N, ...) -> (N * B, ...), camera-major
            return x.transpose(0, 1).flatten(0, 1)

        depth = torch.cat([rows((d if s == 0 else F.interpolate(d, (H, W), mode='bilinear', align_corners=False))
                                .reshape(B, N, 1, H, W))
                           for s, d in enumerate(out.depth[:scales])])  # rows (scale, camera, b)
        mask = masks.flatten(0, 1) if masks is not None else None
        identity = None if out.identity is None else out.identity.permute(2, 1, 0, 3, 4, 5).flatten(0, 2)
        return temporal_loss(rows(imgs[:, :, 1]), [rows(imgs[:, :, 0]), rows(imgs[:, :, 2])], depth, rows(K),
                             [rows(out.poses[:, :, 0].float()), rows(out.poses[:, :, 1].float())], mask, N,
                             identity, self.cfg.train.automask)

    @staticmethod
    def identity_errors(images: Tensor) -> Tensor:
        """(B, N, 3, 3, H, W) frames -> (B, N, 2, 1, H, W): ``Forward.identity``, which depends on the
        images alone (a third of the temporal term's photometric work at two decoder scales)."""
        B, N, _, _, H, W = images.shape
        imgs = images.flatten(0, 1)
        err = identity_error(imgs[:, 1], [imgs[:, 0], imgs[:, 2]])  # rows (context, sample x camera)
        return err.reshape(2, B, N, 1, H, W).permute(1, 2, 0, 3, 4, 5)

    def _spatial(self, imgs: Tensor, out: Forward, K: Tensor, masks: Tensor | None, E: Tensor,
                 frames: tuple[int, ...] = (0, -1, 1), targets: frozenset[int] | None = None,
                 times: Tensor | None = None) -> Tensor:
        """Spatial / spatio-temporal term: every camera (of ``targets``, default all) against its
        neighbours at t-1, t, t+1 (of ``frames``: 0 alone is the purely spatial term), one batch.
        ``times`` (B, N, 3): each image's capture stamp; with the pose net's motion, each source is
        placed at its own stamp (capture_times.py), else every image of frame t at one instant."""
        tc = self.cfg.train
        B, N, _, _, H, W = imgs.shape
        neighbors = [ns if targets is None or c in targets else [] for c, ns in enumerate(self.neighbors)]
        pairs = [(c, n, k) for c in range(N) for n in neighbors[c] for k in frames]
        if not pairs:
            return imgs.new_zeros(())
        dev = imgs.device
        when = {0: 0, -1: 1, 1: 2}  # source frame -> its index in P below
        c_idx, n_idx = (torch.tensor(v, device=dev) for v in list(zip(*pairs, strict=True))[:2])
        k_idx = torch.tensor([when[k] for _, _, k in pairs], device=dev)
        rank = {c: r for r, c in enumerate(c for c in range(N) if neighbors[c])}
        n_slots = max(len(nb) for nb in neighbors) * 3
        slots = torch.tensor([rank[c] * n_slots + 3 * neighbors[c].index(n) + when[k] for c, n, k in pairs],
                             device=dev)
        E_st = (E[..., n_idx, :, :] @ invert_transform(E[..., c_idx, :, :])).float()  # (P | B P, 4, 4)
        if times is not None and out.poses is not None:  # the source at its own capture instant, not the target's
            E_st = capture_motion(out.poses, times, c_idx, n_idx) @ E_st                # (B, P, 4, 4)
        if frames == (0,):  # same-time pairs only: the rig's transforms alone, no ego-motion
            T = E_st.expand(B, *E_st.shape[-3:]) if E_st.dim() == 3 else E_st
        else:
            assert out.poses is not None, 'spatio-temporal pairs need the pose net'
            eye = torch.eye(4, device=dev).expand(B, N, 4, 4)
            P = torch.stack([eye, out.poses[:, :, 0].float(), out.poses[:, :, 1].float()], 2)  # frames t, t-1, t+1
            T = P[:, n_idx, k_idx] @ E_st                                                       # (B, P, 4, 4)

        def rows(x: Tensor) -> Tensor:  # (B, P, ...) -> (P * B, ...), pair-major
            return x.transpose(0, 1).flatten(0, 1)

        # gathers along one leading dim (index_select copies whole images; fancy indexing was 4x slower)
        frames = imgs.permute(1, 2, 0, 3, 4, 5).reshape(N * 3, B, *imgs.shape[3:])   # (camera, frame), b
        k_frame = torch.tensor([1 + k for _, _, k in pairs], device=dev)
        targets = torch.tensor(list(rank), device=dev)  # cameras with neighbours, in rank order
        target = frames.index_select(0, targets * 3 + 1).flatten(0, 1)
        sources = frames.index_select(0, n_idx * 3 + k_frame).flatten(0, 1)
        depth = out.depth[0].reshape(B, N, 1, H, W).transpose(0, 1)
        d_t = depth.index_select(0, c_idx).flatten(0, 1)
        K_t, K_s = rows(K[:, c_idx]), rows(K[:, n_idx])
        m_t = masks.index_select(0, targets).flatten(0, 1) if masks is not None else None
        m_s = masks.index_select(0, n_idx).flatten(0, 1) if masks is not None else None
        d_s = None
        if tc.spatial_occlusion > 0:  # the neighbour's own depth, known at time t only
            same_time = torch.tensor([k == 0 for _, _, k in pairs], device=dev)[:, None, None, None, None]
            d_s = torch.where(same_time, depth.index_select(0, n_idx).detach(), UNSEEN_DEPTH).flatten(0, 1)
        spatial = imgs.new_zeros(())
        for level in range(tc.spatial_levels):  # coarse levels widen the basin of the extrinsics
            f = 2**level
            spatial = spatial + spatial_loss(
                _down(target, f), _down(sources, f), _down(d_t, f), _scale_K(K_t, f), _scale_K(K_s, f), rows(T),
                slots, n_slots, (tc.crop_top, tc.crop_bottom), _down_mask(m_t, f), _down_mask(m_s, f),
                None if d_s is None else _down(d_s, f), tc.spatial_occlusion)
        return spatial

    def _spatial_hires(self, batch: Batch, out: Forward, K: Tensor, masks: Tensor | None, E: Tensor,
                       f: int, frames: tuple[int, ...], targets: frozenset[int] | None = None) -> Tensor:
        """The spatial term at ``f`` x the training resolution: ``batch.hires``, the finest depth (and
        the masks) resized to it, the intrinsics scaled to match, the ego-motion as it is."""
        if batch.hires is None or batch.hires.shape[-1] != f * batch.images.shape[-1]:
            raise MethodError(f'a stage at {f}x the training resolution needs samples ingested with it '
                              '(train.stages.<stage>.resolution is read when the bag or topics are ingested)')
        assert out.depth is not None
        H, W = batch.hires.shape[-2:]
        depth = F.interpolate(out.depth[0], (H, W), mode='bilinear', align_corners=False)
        masks_h = None if masks is None else F.interpolate(masks.flatten(0, 1), (H, W), mode='nearest').reshape(
            *masks.shape[:2], 1, H, W)
        return self._spatial(batch.hires, Forward([depth], out.poses), _scale_K(K, 1.0 / f), masks_h, E, frames,
                             targets, self._capture_times(batch))

    def _capture_times(self, batch: Batch) -> Tensor | None:
        """The batch's capture stamps where train.capture_times places each image at its own."""
        return batch.times if self.cfg.train.capture_times else None

    def losses(self, batch: Batch, out: Forward, terms: frozenset[str], temporal_scales: int = 0,
               spatial_frames: int = 0, resolution: int = 1, extrinsics: Tensor | None = None,
               spatial_targets: frozenset[int] | None = None) -> dict[str, Tensor]:
        """The loss ``terms`` of one batch; ``temporal_scales`` > 0 keeps the temporal term to that
        many of the finest decoder scales (the coarse ones shape the depth decoder, not the poses);
        ``spatial_frames`` 1 keeps the spatial term to same-time pairs (no ego-motion needed);
        ``resolution`` > 1 computes the spatial term on ``batch.hires`` with the depth resized to it;
        ``extrinsics`` (N | B N, 4, 4) replaces the rig's (photometric_uncertainty's changed rigs);
        ``spatial_targets`` keeps the spatial term to those target cameras' shares (the term is
        their sum; photometric_uncertainty's curvature needs only the shares a camera enters)."""
        tc = self.cfg.train
        B, N = batch.size
        result: dict[str, Tensor] = {}
        # (N, 4, 4) float64, or (B, N, 4, 4) with per-sequence residuals
        E = extrinsics if extrinsics is not None else self.rig.stacked(
            batch.sequence if self.rig.sequences > 1 else None)
        if self.rig.sequences > 1 and terms & {'spatial', 'pose_consistency'}:
            result['sequence_residual'] = (tc.sequence_residual_weight * self.rig.residual_penalty()).float()
        if 'pose_consistency' in terms:
            assert out.poses is not None, 'the pose-consistency term needs the pose net'
            with record_function('loss.pose_consistency'):
                loss, parts = pose_consistency_loss(E, out.poses, self.ref_index, tc.pose_rot_weight,
                                                    self.pose_trans_weight)
            result['pose_consistency'] = loss.float()
            result.update({k: v.float() for k, v in parts.items()})
        if out.depth is None:
            return result
        if self.scale_depth:
            out = Forward(self._scaled_depth(out.depth, B), out.poses, out.identity)
        imgs = batch.images  # (B, N, 3, 3, H, W)
        H, W = imgs.shape[-2:]
        K = self.intrinsics(batch.K)
        masks = self.masks[:, None].expand(N, B, 1, H, W) if self.use_masks else None  # (N, B, 1, H, W)
        n_temporal = min(temporal_scales, len(out.depth)) if temporal_scales > 0 else len(out.depth)
        if 'temporal' in terms:
            assert out.poses is not None, 'the temporal term needs the pose net'
            with record_function('loss.temporal'):
                temporal = self._temporal(imgs, out, K, masks, n_temporal)
        if 'spatial' in terms:
            with record_function('loss.spatial'):
                frames = (0,) if spatial_frames == 1 else (0, -1, 1)
                if resolution > 1:
                    spatial = self._spatial_hires(batch, out, K, masks, E, resolution, frames, spatial_targets)
                else:
                    spatial = self._spatial(imgs, out, K, masks, E, frames, spatial_targets,
                                            self._capture_times(batch))
        smooth = imgs.new_zeros(())
        for s, d in enumerate(out.depth):
            if 'smooth' in terms:
                with record_function('loss.smooth'):
                    img_s = F.interpolate(imgs[:, :, 1].flatten(0, 1), d.shape[-2:], mode='area') if s else \
                        imgs[:, :, 1].flatten(0, 1)
                    smooth = smooth + smoothness_loss(d, img_s) / (2**s)
        n_scales = len(out.depth)
        if 'temporal' in terms:
            result['temporal'] = temporal / n_temporal
        if 'spatial' in terms:
            result['spatial'] = tc.spatial_weight * spatial / tc.spatial_levels
        if 'smooth' in terms:
            result['smooth'] = tc.smooth_weight * smooth / n_scales
        return result
