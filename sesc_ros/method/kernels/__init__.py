"""Compiled CPU kernels for the losses' largest memory-bound work (one C file each in this folder): built
once with the machine's C compiler into a per-user cache, loaded with ctypes (which releases the GIL
during a call), and used for float32 CPU tensors. Where no compiler is found or a build fails, the
torch code they stand in for runs instead: the same numbers to float rounding (docs/benchmarks.md
"Session 34" has the speeds).

``SESC_KERNELS=torch`` in the environment keeps the torch code; the cache lives in ``$SESC_CACHE_DIR``
(default ``$XDG_CACHE_HOME/sesc_ros`` or ``~/.cache/sesc_ros``).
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
from collections.abc import Callable
from pathlib import Path

from torch import Tensor

HERE = Path(__file__).parent
# -march=native: built on the machine that runs it (the cache key names the CPU); no FMA contraction,
# so the arithmetic rounds as torch's separate passes do
FLAGS = ('-O3', '-march=native', '-ffp-contract=off', '-fPIC', '-shared', '-pthread')
_log = logging.getLogger(__name__)
_loaded: dict[str, ctypes.CDLL | None] = {}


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


def _compiler() -> str | None:
    for name in (os.environ.get('CC', ''), 'cc', 'gcc', 'clang'):
        found = shutil.which(name) if name else None
        if found:
            return found
    return None


def build(name: str) -> Path:
    """The compiled library of ``<name>.c`` in this folder, built if the cache has none (raises OSError or
    CalledProcessError when it cannot be built)."""
    compiler = _compiler()
    if compiler is None:
        raise OSError('no C compiler (cc, gcc, clang, or $CC) on PATH')
    source = HERE / f'{name}.c'
    headers = [h.read_bytes() for h in sorted(HERE.glob('*.h'))]
    key = hashlib.sha256(b'\0'.join([source.read_bytes(), *headers, ' '.join(FLAGS).encode(), compiler.encode(),
                                     _cpu_tag().encode(), platform.machine().encode()])).hexdigest()[:16]
    lib = cache_dir() / f'{name}-{key}.so'
    if lib.exists():
        return lib
    lib.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=lib.parent) as tmp:  # built aside, then renamed: no half-written file
        out = Path(tmp) / lib.name
        subprocess.run([compiler, *FLAGS, '-o', str(out), str(source), '-lm'], check=True, capture_output=True,
                       text=True, timeout=120)
        os.replace(out, lib)
    return lib


def library(name: str, declare: Callable[[ctypes.CDLL], None]) -> ctypes.CDLL | None:
    """The loaded kernel ``name`` (``declare`` sets its functions' argument types), or None: the torch
    code. Built and loaded on first use; a failure is logged once."""
    if name not in _loaded:
        lib = None
        if os.environ.get('SESC_KERNELS', '').lower() != 'torch':
            try:
                lib = ctypes.CDLL(str(build(name)))
                declare(lib)
            except (OSError, subprocess.SubprocessError, AttributeError) as exc:
                detail = getattr(exc, 'stderr', '') or exc
                _log.warning('the %s kernel could not be built (%s); using the torch code', name, detail)
                lib = None
        _loaded[name] = lib
    return _loaded[name]


def set_enabled(enabled: bool) -> None:
    """Use the kernels (True: load them as on first use) or the torch code (False); for tests and benches."""
    _loaded.clear()
    if not enabled:
        _loaded.update({p.stem: None for p in HERE.glob('*.c')})


def build_all() -> list[Path]:
    """Every kernel's library (make setup builds them, so that a missing compiler shows there)."""
    return [build(p.stem) for p in sorted(HERE.glob('*.c'))]


def pointer(t: Tensor, kind: type = ctypes.c_float) -> ctypes._Pointer:
    """A contiguous tensor's data as a C pointer to ``kind`` (float by default)."""
    return ctypes.cast(t.data_ptr(), ctypes.POINTER(kind))


def check(rc: int, name: str) -> None:
    """A kernel's return code: 0 is success, anything else its scratch could not be allocated."""
    if rc:
        raise MemoryError(f'the {name} kernel could not allocate its scratch')
