"""The photometric error's compiled CPU kernel (``photometric_kernel.c``): built once with the machine's C
compiler into a per-user cache, loaded with ctypes, and used by ``photometric.photometric_error`` for
float32 CPU tensors. Where no compiler is found or the build fails, the torch path runs instead (the
same numbers to float rounding; docs/benchmarks.md "Session 34" has the speeds).

``SESC_PHOTOMETRIC_KERNEL=torch`` in the environment keeps the torch path; the cache lives in
``$SESC_CACHE_DIR`` (default ``$XDG_CACHE_HOME/sesc_ros`` or ``~/.cache/sesc_ros``).
"""

from __future__ import annotations

import ctypes
import hashlib
import logging
import os
import platform
import shutil
import subprocess
import tempfile
from pathlib import Path

import torch
from torch import Tensor

SOURCE = Path(__file__).with_name('photometric_kernel.c')
# -march=native: built on the machine that runs it (the cache key names the CPU); no FMA contraction,
# so the arithmetic rounds as torch's separate passes do
FLAGS = ('-O3', '-march=native', '-ffp-contract=off', '-fPIC', '-shared', '-pthread')
_log = logging.getLogger(__name__)
_state: dict[str, object] = {}


def cache_dir() -> Path:
    env = os.environ.get('SESC_CACHE_DIR')
    if env:
        return Path(env)
    base = os.environ.get('XDG_CACHE_HOME') or str(Path.home() / '.cache')
    return Path(base) / 'sesc_ros'


def _cpu_tag() -> str:
    """What -march=native depends on: the CPU's model and flags."""
    try:
        lines = Path('/proc/cpuinfo').read_text().splitlines()
        keep = [ln for ln in lines if ln.startswith(('model name', 'flags', 'Features', 'CPU part'))][:4]
        return '\n'.join(keep)
    except OSError:
        return platform.processor()


def _library_path(compiler: str) -> Path:
    key = hashlib.sha256(b'\0'.join([SOURCE.read_bytes(), ' '.join(FLAGS).encode(), compiler.encode(),
                                     _cpu_tag().encode(), platform.machine().encode()])).hexdigest()[:16]
    return cache_dir() / f'photometric_kernel-{key}.so'


def _compiler() -> str | None:
    for name in (os.environ.get('CC', ''), 'cc', 'gcc', 'clang'):
        if name and shutil.which(name):
            return shutil.which(name)
    return None


def build() -> Path:
    """The compiled library's path, building it if the cache has none (raises OSError /
    CalledProcessError when it cannot be built)."""
    compiler = _compiler()
    if compiler is None:
        raise OSError('no C compiler (cc, gcc, clang, or $CC) on PATH')
    lib = _library_path(compiler)
    if lib.exists():
        return lib
    lib.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=lib.parent) as tmp:  # built aside, then renamed: no half-written file
        out = Path(tmp) / lib.name
        subprocess.run([compiler, *FLAGS, '-o', str(out), str(SOURCE), '-lm'], check=True, capture_output=True,
                       text=True, timeout=120)
        os.replace(out, lib)
    return lib


def _load() -> ctypes.CDLL | None:
    if os.environ.get('SESC_PHOTOMETRIC_KERNEL', '').lower() == 'torch':
        return None
    try:
        lib = ctypes.CDLL(str(build()))
    except (OSError, subprocess.SubprocessError) as exc:
        detail = getattr(exc, 'stderr', '') or exc
        _log.warning('the photometric kernel could not be built (%s); using the torch path', detail)
        return None
    f32, i64 = ctypes.POINTER(ctypes.c_float), ctypes.c_int64
    i64p = ctypes.POINTER(ctypes.c_int64)
    lib.sesc_photometric_forward.argtypes = [f32] * 4 + [i64p, i64, i64, f32] + [i64] * 4 + [ctypes.c_int]
    lib.sesc_photometric_backward.argtypes = [f32] * 4 + [i64p, i64, i64, f32, f32] + [i64] * 4 + [ctypes.c_int]
    for fn in (lib.sesc_photometric_forward, lib.sesc_photometric_backward):
        fn.restype = ctypes.c_int
    return lib


def library() -> ctypes.CDLL | None:
    """The loaded kernel, or None (the torch path); built and loaded on first use."""
    if 'lib' not in _state:
        _state['lib'] = _load()
    return _state['lib']  # type: ignore[return-value]


def set_enabled(enabled: bool) -> None:
    """Use the kernel (True: load it as on first use) or the torch path (False); for tests and benches."""
    _state.pop('lib', None)
    if not enabled:
        _state['lib'] = None


def applies(*tensors: Tensor) -> bool:
    """Whether the kernel takes these tensors: float32 (B, C, H, W) on the CPU, H and W at least 2."""
    x = tensors[0]
    return (x.dim() == 4 and x.shape[-1] >= 2 and x.shape[-2] >= 2 and x.numel() > 0
            and all(t.device.type == 'cpu' and t.dtype == torch.float32 for t in tensors)
            and library() is not None)


def _ptr(t: Tensor, kind: type = ctypes.c_float) -> ctypes._Pointer:
    return ctypes.cast(t.data_ptr(), ctypes.POINTER(kind))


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
    rc = fn(_ptr(x), _ptr(y), _ptr(mu_y), _ptr(yy), _ptr(offsets, ctypes.c_int64), y.shape[2] * y.shape[3],
            y.shape[3], *(_ptr(t) for t in outputs), B, C, H, W, torch.get_num_threads())
    if rc:
        raise MemoryError('the photometric kernel could not allocate its scratch')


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
