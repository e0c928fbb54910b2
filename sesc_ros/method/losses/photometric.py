"""Photometric error ``0.85 (1 - SSIM) / 2 + 0.15 |I - I'|`` (SSIM on 3x3 windows, reflection padding).

``photometric_error`` runs as one autograd node with a hand-written backward (``_PhotometricError``):
the SSIM's per-pixel arithmetic is a few dozen elementwise passes over the largest tensors of a
step, and autograd's graph of it stores and replays each. ``ssim`` is the plain definition. On the CPU
in float32 the same arithmetic runs as a compiled C kernel (``kernels/photometric.c``), which also reads a
target shared by several predictions, or a band of its columns, in place instead of copying it per pair.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor
from torch.nn import functional as F

from ..kernels import photometric as photometric_kernel

C1, C2 = 0.01**2, 0.03**2


def _box3(x: Tensor) -> Tensor:
    """3x3 mean of a reflection-padded (.., H+2, W+2) tensor -> (.., H, W); separable slices
    (several times faster on CPU than avg_pool2d, forward and backward)."""
    rows = x[..., :-2, :] + x[..., 1:-1, :]
    rows += x[..., 2:, :]  # in place: each fresh full-size temporary costs more than its arithmetic here
    out = rows[..., :-2] + rows[..., 1:-1]
    out += rows[..., 2:]
    return out.div_(9.0)


class _ReflectBox3(torch.autograd.Function):
    """3x3 mean with reflection padding, (.., H, W) -> (.., H, W), with a hand-written backward.

    Autograd's backward of the padded slices zero-fills and copies a full tensor per slice (a
    third of a step's loss time, torch.profiler); the adjoint of a box filter is a box filter of the
    zero-padded gradient, and the adjoint of reflection padding folds the border back in.
    """

    @staticmethod
    def forward(ctx, x: Tensor) -> Tensor:  # type: ignore[override]
        return _box3(F.pad(x, (1, 1, 1, 1), mode='reflect'))

    @staticmethod
    def backward(ctx, g: Tensor) -> Tensor:  # type: ignore[override]
        return _box3_padded_adjoint(g)


def _box3_padded_adjoint(g: Tensor) -> Tensor:
    """The adjoint of ``_box3_padded``: a box filter of the zero-padded ``g``, the reflected border folded back."""
    return _fold_reflected_border(_box3(F.pad(g, (2, 2, 2, 2))))


def _fold_reflected_border(gp: Tensor) -> Tensor:
    """The gradient w.r.t. the reflection-padded input, (.., H + 2, W + 2) -> the input's (.., H, W)."""
    gx = gp[..., 1:-1, 1:-1].clone()
    # padded row 0 is input row 1, padded row H + 1 is input row H - 2 (likewise columns, corners)
    gx[..., 1, :] += gp[..., 0, 1:-1]
    gx[..., -2, :] += gp[..., -1, 1:-1]
    gx[..., :, 1] += gp[..., 1:-1, 0]
    gx[..., :, -2] += gp[..., 1:-1, -1]
    gx[..., 1, 1] += gp[..., 0, 0]
    gx[..., 1, -2] += gp[..., 0, -1]
    gx[..., -2, 1] += gp[..., -1, 0]
    gx[..., -2, -2] += gp[..., -1, -1]
    return gx


def _padded_buffer(like: Tensor, channels: int, pad: int) -> tuple[Tensor, Tensor]:
    """An unfilled (B, channels, H + 2 pad, W + 2 pad) tensor and the view of its interior, where the
    parts of a box filter's input are written in place: the same bits as ``F.pad(torch.cat(parts))``
    without the concatenated copy and the padded one (the step's largest tensors; memory-bound)."""
    B, _, H, W = like.shape
    buf = like.new_empty(B, channels, H + 2 * pad, W + 2 * pad)
    return buf, buf[..., pad:-pad, pad:-pad]


def _reflect_border_(buf: Tensor) -> Tensor:
    """Fill a 1-pixel border from the interior as ``F.pad(.., mode='reflect')`` does (rows, then
    columns over every row, which sets the corners)."""
    buf[..., 0, 1:-1] = buf[..., 2, 1:-1]
    buf[..., -1, 1:-1] = buf[..., -3, 1:-1]
    buf[..., :, 0] = buf[..., :, 2]
    buf[..., :, -1] = buf[..., :, -3]
    return buf


def _zero_border_(buf: Tensor, pad: int) -> Tensor:
    buf[..., :pad, :].zero_()
    buf[..., -pad:, :].zero_()
    buf[..., pad:-pad, :pad].zero_()
    buf[..., pad:-pad, -pad:].zero_()
    return buf


def _box3_padded(x: Tensor) -> Tensor:
    """3x3 mean with reflection padding at the border (same shape as ``x``)."""
    return _ReflectBox3.apply(x)


@dataclass
class TargetStats:
    """A target image's share of SSIM (its 3x3 mean and mean square), computed once for all the
    views compared with it; per pixel the same numbers as computing it with each view."""

    image: Tensor
    mean: Tensor
    mean_sq: Tensor

    def select(self, index: Tensor) -> TargetStats:
        """The stats of batch rows ``index`` (a target repeated for several source views); index_select
        copies whole rows, 2-5x faster than indexing with a tensor (the same bits)."""
        return TargetStats(*(t.index_select(0, index) for t in (self.image, self.mean, self.mean_sq)))


def target_stats(y: Tensor) -> TargetStats:
    mean, mean_sq = _box3_padded(torch.cat([y, y * y], 1)).split(y.shape[1], 1)
    return TargetStats(y, mean, mean_sq)


def ssim(x: Tensor, y: Tensor | TargetStats) -> Tensor:
    """Per-pixel SSIM dissimilarity ``(1 - SSIM) / 2`` clamped to [0, 1]."""
    t = y if isinstance(y, TargetStats) else target_stats(y)
    C = x.shape[1]
    mu_x, xx, xy = _box3_padded(torch.cat([x, x * x, x * t.image], 1)).split(C, 1)
    mu_y, yy = t.mean, t.mean_sq
    sigma_x, sigma_y, sigma_xy = xx - mu_x**2, yy - mu_y**2, xy - mu_x * mu_y
    n = (2 * mu_x * mu_y + C1) * (2 * sigma_xy + C2)
    d = (mu_x**2 + mu_y**2 + C1) * (sigma_x + sigma_y + C2)
    return ((1 - n / d) / 2).clamp(0, 1)


class _PhotometricError(torch.autograd.Function):
    """``photometric_error`` of a prediction against a constant target (its image and SSIM share),
    as one node: the forward computes in place where it can and keeps the few tensors the
    backward's closed form needs. The gradient flows to the prediction only."""

    @staticmethod
    def forward(ctx, x: Tensor, y: Tensor, mu_y: Tensor, yy: Tensor) -> Tensor:  # type: ignore[override]
        C = x.shape[1]
        buf, inner = _padded_buffer(x, 3 * C, 1)  # [x, x^2, x y], reflection-padded
        inner[:, :C] = x
        torch.mul(x, x, out=inner[:, C:2 * C])
        torch.mul(x, y, out=inner[:, 2 * C:])
        mu_x, xx, xy = _box3(_reflect_border_(buf)).split(C, 1)
        ab = mu_x * mu_y
        n1 = (2 * ab).add_(C1)                    # 2 mu_x mu_y + C1
        n2 = (xy - ab).mul_(2).add_(C2)           # 2 sigma_xy + C2
        a2 = mu_x * mu_x
        b2 = mu_y * mu_y
        d1 = (a2 + b2).add_(C1)                   # mu_x^2 + mu_y^2 + C1
        d2 = (xx - a2).add_(yy).sub_(b2).add_(C2)  # sigma_x + sigma_y + C2
        d = d1 * d2
        r = (n1 * n2).div_(d)
        s = r.neg().add_(1).mul_(0.5)             # (1 - SSIM) / 2
        inside = (s >= 0) & (s <= 1)              # the clamp passes the gradient here only
        diff = x - y
        err = s.clamp_(0, 1).mean(1, keepdim=True).mul_(0.85).add_(diff.abs().mean(1, keepdim=True), alpha=0.15)
        ctx.save_for_backward(x, y, mu_x, mu_y, n1, n2, d1, d2, d, r, inside, diff)
        return err

    @staticmethod
    def backward(ctx, g: Tensor) -> tuple[Tensor, None, None, None]:  # type: ignore[override]
        x, y, mu_x, mu_y, n1, n2, d1, d2, d, r, inside, diff = ctx.saved_tensors
        C = x.shape[1]
        g_n = (g * (-0.85 / (2 * C))).mul(inside).div_(d)  # of n = n1 n2 (SSIM = n / d)
        g_d = -(g_n * r)
        # the box filter's inputs were x, x^2 and x y: mu_x, xx (through d2) and xy (through n2); their
        # gradients go straight into the zero-padded input of the box filter's adjoint
        buf, inner = _padded_buffer(x, 3 * C, 2)
        g_mu, g_d2 = inner[:, :C], inner[:, C:2 * C]
        g_n1, g_n2, g_d1 = g_n * n2, g_n * n1, g_d * d2
        torch.mul(g_d, d1, out=g_d2)
        torch.mul((g_n1 - g_n2).mul_(mu_y).add_((g_d1 - g_d2).mul_(mu_x)), 2, out=g_mu)
        torch.mul(g_n2, 2, out=inner[:, 2 * C:])
        g_x, g_xx, g_xy = _fold_reflected_border(_box3(_zero_border_(buf, 2))).split(C, 1)
        g_l1 = diff.sign().mul_(g * (0.15 / C))  # saved tensors stay intact (retain_graph)
        return g_x.add_(g_xx.mul_(x).mul_(2)).add_(g_xy.mul_(y)).add_(g_l1), None, None, None


class _CompiledPhotometricError(torch.autograd.Function):
    """``_PhotometricError`` through the compiled CPU kernel (``kernels/photometric.c``): one pass per image
    forward, two backward, in place of two dozen passes over the whole batch, each prediction read
    against its target's rows in place (``offsets``); the same arithmetic."""

    @staticmethod
    def forward(ctx, x: Tensor, y: Tensor, mu_y: Tensor, yy: Tensor, offsets: Tensor) -> Tensor:  # type: ignore[override]
        x = x.contiguous()
        ctx.save_for_backward(x, y, mu_y, yy, offsets)
        return photometric_kernel.forward(x, (y, mu_y, yy), offsets)

    @staticmethod
    def backward(ctx, g: Tensor) -> tuple[Tensor | None, ...]:  # type: ignore[override]
        x, y, mu_y, yy, offsets = ctx.saved_tensors
        return photometric_kernel.backward(x, (y, mu_y, yy), offsets, g.contiguous()), None, None, None, None


def photometric_error_reference(pred: Tensor, target: Tensor | TargetStats) -> Tensor:
    """``photometric_error`` by its definition, through autograd (the tests' reference; a target
    that carries a gradient)."""
    image = target.image if isinstance(target, TargetStats) else target
    l1 = (pred - image).abs().mean(1, keepdim=True)
    return 0.85 * ssim(pred, target).mean(1, keepdim=True) + 0.15 * l1


def _band(x: Tensor, rows: Tensor, col0: Tensor, width: int) -> Tensor:
    """``x[rows[b], :, :, col0[b]:col0[b] + width]`` as (len(rows), C, H, width): one copy of the bytes
    needed (a copy of whole rows first, then a gather of columns, moved 2.6x the time)."""
    return x.unfold(-1, width, 1)[rows, :, :, col0]


def select_target(target: TargetStats, rows: Tensor, col0: Tensor | None = None, width: int = 0) -> TargetStats:
    """The stats of target rows ``rows``, and with ``col0`` their columns ``col0[b]`` on (``width`` of them)."""
    if col0 is None:
        return target.select(rows)
    return TargetStats(*(_band(t, rows, col0, width) for t in (target.image, target.mean, target.mean_sq)))


def photometric_error(pred: Tensor, target: Tensor | TargetStats, rows: Tensor | None = None,
                      col0: Tensor | None = None) -> Tensor:
    """(B, C, H, W) images -> (B, 1, H, W) error; ``target`` may carry its precomputed stats. ``rows`` (B,):
    compare ``pred[b]`` with target row ``rows[b]`` (a target shared by several views), and ``col0`` (B,):
    with that row's columns from ``col0[b]`` on, as many as ``pred`` has (a band of a wider target)."""
    t = target if isinstance(target, TargetStats) else target_stats(target)
    if torch.is_grad_enabled() and any(v.requires_grad for v in (t.image, t.mean, t.mean_sq)):
        return photometric_error_reference(pred, t if rows is None else select_target(t, rows, col0, pred.shape[-1]))
    if photometric_kernel.applies(pred, t.image, t.mean, t.mean_sq):
        y, mu_y, yy = (v.contiguous() for v in (t.image, t.mean, t.mean_sq))
        offsets = photometric_kernel.target_offsets(y, rows, col0, pred.shape[0])
        return _CompiledPhotometricError.apply(pred, y, mu_y, yy, offsets)
    if rows is not None:
        t = select_target(t, rows, col0, pred.shape[-1])
    return _PhotometricError.apply(pred, t.image, t.mean, t.mean_sq)
