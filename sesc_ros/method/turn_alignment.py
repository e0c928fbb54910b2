"""Each camera's turn about one axis with the odometry's signed angle, not the pose net's own axis.

Velocity and yaw-rate scaling set the length of the pose net's rotation to the angle the odometry
turned, keeping the net's axis and its sign. Where the net barely sees a turn (a tight corner at low
speed: 0.01-0.1 deg predicted for 1.7 deg turned on the stereo bench drive) its axis is noise, and the
scaling blows that noise up to the full angle: 8 of 64 turning intervals of one camera turned the wrong
way (docs/benchmarks.md "Session 36"), and in the spatio-temporal pairs those rotations move each
camera's position along the direction of travel. Here each camera gets one turning axis for the
polish (whose networks are frozen): the slope of the net's rotation vectors regressed on the odometry's
signed yaw (its direction and sign; 0.3-0.4 deg from the truth on that drive), or, with ``road``, the
normal of a plane fitted to the bottom rows of the camera's trained depth, signed by that slope (a
vehicle on a road turns about the road's normal; 0.1-0.2 deg). The rotation's component along the axis
is then the odometry's signed angle; the net keeps the components square to it (the pitch and roll it
sees).

With ``road``, a camera whose bottom rows are not a plane (too few inliers, a height below
``MIN_HEIGHT_M``) or whose normal is more than ``MAX_TILT_DEG`` from the net's axis turns about the
net's axis.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import torch
from torch import Tensor

from ..sample import Sample, collate

MAX_SAMPLES = 48        # samples whose depth and ego-motion the estimate reads
CHUNK = 8               # of them through the networks at a time
MIN_SPEED_MPS = 1.0     # a sample slower than this shows no turning
MIN_INLIERS = 0.3       # the share of the bottom rows' points the plane must explain
MIN_HEIGHT_M = 0.2      # a camera nearer its plane than this is not looking at the road
MAX_TILT_DEG = 5.0      # a normal further from the net's axis than this is not the road's
INLIER_BAND = 0.05      # a point is on the plane within this share of the camera's height
MAX_RANGE_M = 40.0      # points further than this are too coarse for the fit
MIN_TURN_DEG = 0.2      # an interval turning less than this counts as straight in ``CameraTurn.wrong_way``


@dataclass
class CameraTurn:
    """One camera's turning axis (camera frame, ``aa ~ yaw * axis``), where it came from (``net`` or
    ``road``), the road plane's fit, the angle between the net's axis and the road's normal, and why
    the road's was not used (``reason``)."""

    axis: tuple[float, float, float] | None
    source: str
    wrong_way: float = 0.0  # the share of the intervals turning over MIN_TURN_DEG that the net turned the other way
    height_m: float = 0.0
    inliers: float = 0.0
    tilt_deg: float = 0.0
    reason: str = ''


def _plane_through(p: Tensor) -> tuple[Tensor, Tensor]:
    """Unit normals (..., 3) towards the camera and heights (...) of the planes through the point
    triples ``p`` (..., 3, 3): ``n . x + h = 0`` with ``h > 0``."""
    n = torch.linalg.cross(p[..., 1, :] - p[..., 0, :], p[..., 2, :] - p[..., 0, :])
    n = n / n.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    h = -(n * p[..., 0, :]).sum(-1)
    flip = torch.where(h < 0, -1.0, 1.0).to(n)
    return n * flip[..., None], h * flip


def fit_plane(points: Tensor, hypotheses: int = 256, iters: int = 4) -> tuple[Tensor, float, float]:
    """Unit normal (towards the camera), height and inlier share of the dominant plane through
    ``points`` (M, 3): the best of ``hypotheses`` planes through random point triples (seeded: the
    same points give the same plane), then least squares over the points within ``INLIER_BAND`` of
    the camera's height from it, refitted ``iters`` times. A wall or a parked car in the bottom rows
    is a smaller plane than the road."""
    points = points.double()
    g = torch.Generator(device='cpu').manual_seed(0)
    probe = points[torch.randint(len(points), (min(len(points), 20_000),), generator=g).to(points.device)]
    triples = probe[torch.randint(len(probe), (hypotheses, 3), generator=g).to(points.device)]
    n, h = _plane_through(triples)                                           # (K, 3), (K,)
    score = ((probe @ n.T + h).abs() < INLIER_BAND * h.abs()).sum(0)         # (K,)
    best = int(score.argmax())
    n, h = n[best], float(h[best])
    keep = (points @ n + h).abs() < INLIER_BAND * abs(h)
    for _ in range(iters):
        if int(keep.sum()) < 3:
            break
        p = points[keep]
        c = p.mean(0)
        n = torch.linalg.svd(p - c, full_matrices=False).Vh[2]
        n = -n if float(n @ c) > 0 else n  # the camera on the normal's side: n . x + h = 0 with h > 0
        h = -float(n @ c)
        keep = (points @ n + h).abs() < INLIER_BAND * abs(h)
    return n, h, float(keep.double().mean())


def turn_about(aa: Tensor, axis: Tensor, angle: Tensor) -> Tensor:
    """Rotation vectors ``aa`` (M, 3) with their component along the unit ``axis`` (M, 3) replaced by
    the signed ``angle`` (M,): the odometry's turn about the camera's axis, the net's rest."""
    return aa - (aa * axis).sum(-1, keepdim=True) * axis + angle[:, None] * axis


def net_axes(aa: Tensor, yaw: Tensor) -> Tensor:
    """(N, 3) the slope of each camera's rotation vectors ``aa`` (M, N, 3) regressed on the signed yaw
    ``yaw`` (M, N) through the origin (zero where nothing turned)."""
    aa, yaw = aa.double(), yaw.double()
    return (aa * yaw[..., None]).sum(0) / yaw.square().sum(0).clamp_min(1e-12)[:, None]


def road_normals(depth: Tensor, K: Tensor, masks: Tensor | None, rows: float
                 ) -> list[tuple[Tensor, float, float] | None]:
    """Per camera, the plane (normal, height, inlier share) of the bottom ``rows`` share of every
    ``depth`` map (B, N, H, W) at intrinsics ``K`` (B, N, 3, 3), usable pixels ``masks`` (N, H, W);
    None where too few points have depth."""
    B, N, H, W = depth.shape
    r0 = min(int(round(H * (1.0 - rows))), H - 1)
    v, u = torch.meshgrid(torch.arange(r0, H, dtype=torch.float64, device=depth.device),
                          torch.arange(W, dtype=torch.float64, device=depth.device), indexing='ij')
    pix = torch.stack([u.reshape(-1), v.reshape(-1), torch.ones_like(u).reshape(-1)])  # (3, P)
    planes: list[tuple[Tensor, float, float] | None] = []
    for i in range(N):
        d = depth[:, i, r0:].double().reshape(B, -1)                                      # (B, P)
        rays = torch.linalg.inv(K[:, i].double()) @ pix                                   # (B, 3, P)
        use = (d > 0.1) & (d < MAX_RANGE_M)
        if masks is not None:
            use &= masks[i, r0:].reshape(1, -1) > 0
        pts = (rays * d[:, None]).transpose(1, 2)[use]
        planes.append(fit_plane(pts) if len(pts) >= 100 else None)
    return planes


def estimate(aa: Tensor, yaw: Tensor, source: str, depth: Tensor | None = None, K: Tensor | None = None,
             masks: Tensor | None = None, rows: float = 0.3) -> tuple[Tensor, list[CameraTurn]]:
    """Each camera's unit turning axis (N, 3) from the net's rotation vectors ``aa`` (M, N, 3) over
    intervals the odometry turned ``yaw`` (M, N), and with ``source`` ``road`` the road planes of
    ``depth`` / ``K`` / ``masks`` (``road_normals``); zero rows where the net never turned."""
    slope = net_axes(aa, yaw)
    N = slope.shape[0]
    planes = road_normals(depth, K, masks, rows) if source == 'road' and depth is not None else [None] * N
    axes = torch.zeros_like(slope)
    facts = []
    for i in range(N):
        if float(slope[i].norm()) < 1e-9:
            facts.append(CameraTurn(None, 'none', reason='the pose net does not turn with the odometry'))
            continue
        d = slope[i] / slope[i].norm()
        axes[i] = d
        turning = yaw[:, i].abs() > math.radians(MIN_TURN_DEG)
        wrong = float(((aa[:, i].double() @ d) * yaw[:, i] < 0)[turning].double().mean()) if turning.any() else 0.0
        fact = CameraTurn(tuple(round(x, 5) for x in d.tolist()), 'net', round(wrong, 3))
        if source == 'road':
            plane = planes[i]
            if plane is None:
                fact.reason = 'no depth in the bottom rows'
            else:
                n, h, share = plane
                n = n if float(n @ d) > 0 else -n
                tilt = float(torch.rad2deg(torch.arccos((n @ d).clamp(-1.0, 1.0))))
                fact.height_m, fact.inliers, fact.tilt_deg = round(h, 4), round(share, 3), round(tilt, 3)
                fact.reason = ('the plane explains too few of the bottom rows' if share < MIN_INLIERS else
                               f'the plane lies {h:.2f} m from the camera' if h < MIN_HEIGHT_M else
                               f'the plane is {tilt:.1f} deg from the turning' if tilt > MAX_TILT_DEG else '')
                if not fact.reason:
                    axes[i] = n
                    fact.axis, fact.source = tuple(round(x, 5) for x in n.tolist()), 'road'
        facts.append(fact)
    return axes, facts


def samples_for_estimate(source: Sequence[Sample]) -> list[Sample]:
    """Up to ``MAX_SAMPLES`` moving samples with the odometry's motion, spread evenly over ``source``
    (by index: the live node's SampleBuffer wraps its indices round and never ends an iteration)."""
    held = [source[i] for i in range(len(source))]
    moving = [s for s in held if abs(s.speed) > MIN_SPEED_MPS and s.motion is not None]
    step = max(len(moving) // MAX_SAMPLES, 1)
    return moving[::step][:MAX_SAMPLES]


@torch.no_grad()
def estimate_for_model(model, source: Sequence[Sample], device: torch.device, axis_source: str, rows: float,
                       gather: Callable[[Tensor], Tensor] | None = None) -> tuple[Tensor, list[CameraTurn]] | None:
    """``estimate`` on ``model``'s current networks (in eval mode, the net's own rotations) over
    ``source``'s moving samples; None without any. ``gather`` (torch.distributed: every rank's rows in
    rank order, ``DistContext.gather_rows``) pools the rows of every rank's share before the fit, so
    that every rank turns its cameras about the same axes; every rank must call it, with samples or
    without."""
    samples = samples_for_estimate(source)
    if not samples and gather is None:
        return None
    modes = [(net, net.training) for net in (model.depth_net, model.pose_net)]
    for net, _ in modes:
        net.eval()
    road = axis_source == 'road'
    N, H, W = len(model.rig.names), model.cfg.model.height, model.cfg.model.width
    try:
        aas, yaws = [torch.zeros(0, N, 3, device=device)], [torch.zeros(0, N, device=device)]
        depths, Ks = [torch.zeros(0, N, H, W, device=device)], [torch.zeros(0, N, 3, 3, device=device)]
        for a in range(0, len(samples), CHUNK):  # a few samples at a time: the live node's memory
            batch = collate(samples[a:a + CHUNK], device)
            B = batch.size[0]
            aas.append(model.raw_rotations(batch).reshape(2 * B, N, 3))  # rows: pairs (t-1, t), (t, t+1)
            yaws.append(model.signed_yaw(batch).reshape(2 * B, N))
            if road:
                depths.append(model.predict_depth(batch)[0].reshape(B, N, H, W))
                Ks.append(model.intrinsics(batch.K))
        pooled = [torch.cat(x) for x in (aas, yaws, depths, Ks)]
        if gather is not None:
            shared = 4 if road else 2  # the road fit pools the depth and intrinsics as well
            pooled[:shared] = [gather(x) for x in pooled[:shared]]
        aa, yaw, depth, K = pooled
        if aa.shape[0] == 0:
            return None
        masks = model.masks[:, 0] if model.use_masks else None
        return estimate(aa, yaw, axis_source, depth if road else None, K if road else None, masks, rows)
    finally:
        for net, mode in modes:
            net.train(mode)
