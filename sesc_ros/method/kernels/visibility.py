"""The overlap band's kernel (``visibility.c``): which target columns each pair's source view sees."""

from __future__ import annotations

import ctypes

import torch
from torch import Tensor

from . import check, pointer
from . import library as _library


def _declare(lib: ctypes.CDLL) -> None:
    f32, i64 = ctypes.POINTER(ctypes.c_float), ctypes.c_int64
    lib.sesc_seen_columns.argtypes = [f32, f32, f32, i64, i64, i64, i64, ctypes.c_float,
                                      ctypes.POINTER(ctypes.c_uint8), ctypes.c_int]
    lib.sesc_seen_columns.restype = ctypes.c_int


def library() -> ctypes.CDLL | None:
    return _library('visibility', _declare)


def applies(depth: Tensor) -> bool:
    """Whether the kernel takes ``depth`` (R, 1, H, W): float32 on the CPU."""
    return depth.device.type == 'cpu' and depth.dtype == torch.float32 and depth.numel() > 0 and library() is not None


def seen_columns(depth: Tensor, A: Tensor, b: Tensor, row0: int, eps: float) -> Tensor:
    """(R, W) bool: the target columns in which the source sees a pixel of ``depth`` (R, 1, H, W), the
    pixels landing at ``q = d (A (u, v, 1)) + b`` (``A`` (R, 3, 3), ``b`` (R, 3, 1); geometry.py)."""
    R, _, H, W = depth.shape
    d = depth.detach().contiguous()
    A = A.detach().to(torch.float32).contiguous()
    b = b.detach().to(torch.float32).contiguous()
    seen = torch.empty(R, W, dtype=torch.uint8)
    check(library().sesc_seen_columns(pointer(d), pointer(A), pointer(b), R, H, W, row0, eps,
                                      pointer(seen, ctypes.c_uint8), torch.get_num_threads()), 'visibility')
    return seen.bool()
