"""The photometric error's kernel (``photometric.c``): the error of a batch of predictions against their
targets, forward and backward, with each prediction read against its target's rows and band of columns in
place (``losses/photometric.py`` has the definition and the torch code)."""

from __future__ import annotations

import ctypes

import torch
from torch import Tensor

from . import check, pointer
from . import library as _library


def _declare(lib: ctypes.CDLL) -> None:
    f32, i64, i64p = ctypes.POINTER(ctypes.c_float), ctypes.c_int64, ctypes.POINTER(ctypes.c_int64)
    lib.sesc_photometric_forward.argtypes = [f32] * 4 + [i64p, i64, i64, f32] + [i64] * 4 + [ctypes.c_int]
    lib.sesc_photometric_backward.argtypes = [f32] * 4 + [i64p, i64, i64, f32, f32] + [i64] * 4 + [ctypes.c_int]
    for fn in (lib.sesc_photometric_forward, lib.sesc_photometric_backward):
        fn.restype = ctypes.c_int


def library() -> ctypes.CDLL | None:
    return _library('photometric', _declare)


def applies(*tensors: Tensor) -> bool:
    """Whether the kernel takes these tensors: float32 (B, C, H, W) on the CPU, H and W at least 2."""
    x = tensors[0]
    return (x.dim() == 4 and x.shape[-1] >= 2 and x.shape[-2] >= 2 and x.numel() > 0
            and all(t.device.type == 'cpu' and t.dtype == torch.float32 for t in tensors)
            and library() is not None)


def target_offsets(target: Tensor, rows: Tensor | None, col0: Tensor | None, count: int) -> Tensor:
    """(count,) int64: where image b's target starts in ``target`` (T, C, H, W): row ``rows[b]`` (default b),
    column ``col0[b]`` (default 0)."""
    plane = target.shape[1] * target.shape[2] * target.shape[3]
    index = torch.arange(count) if rows is None else rows.to('cpu', torch.int64)
    off = index * plane
    return off if col0 is None else off + col0.to('cpu', torch.int64)


def _call(fn: ctypes._CFuncPtr, x: Tensor, targets: tuple[Tensor, Tensor, Tensor], offsets: Tensor,
          *outputs: Tensor) -> None:
    y, mu_y, yy = targets
    B, C, H, W = x.shape
    check(fn(pointer(x), pointer(y), pointer(mu_y), pointer(yy), pointer(offsets, ctypes.c_int64),
             y.shape[2] * y.shape[3], y.shape[3], *(pointer(t) for t in outputs), B, C, H, W, torch.get_num_threads()),
          'photometric')


def forward(x: Tensor, targets: tuple[Tensor, Tensor, Tensor], offsets: Tensor) -> Tensor:
    """(B, 1, H, W) error of ``x`` (contiguous float32 CPU) against the target image and its 3x3 means
    (each contiguous (T, C, H, W')), image b's at element ``offsets[b]`` (``target_offsets``)."""
    err = x.new_empty(x.shape[0], 1, *x.shape[2:])
    _call(library().sesc_photometric_forward, x, targets, offsets, err)
    return err


def backward(x: Tensor, targets: tuple[Tensor, Tensor, Tensor], offsets: Tensor, g: Tensor) -> Tensor:
    """(B, C, H, W) gradient of ``sum(g * error)`` with respect to ``x``."""
    grad = torch.empty_like(x)
    _call(library().sesc_photometric_backward, x, targets, offsets, g, grad)
    return grad
