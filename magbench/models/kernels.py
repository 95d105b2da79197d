"""Compiled kernels: C sources of this package, built with the system's C compiler at first use and
called through ctypes; numpy code does the same work where no compiler is found. full_model.c:
ml-joint's per-sample pieces (full_model.Fused, full_model.turn); kinematics.c: the time-offset
fit's residual (kinematics.Streams.offset_products, kinematics.offset_rotvecs).

$MAGBENCH_KERNEL chooses: ``auto`` (the default: compiled if it builds, else numpy), ``numpy``, or
``c`` (compiled, else an error). A built library is kept in the cache folder ($MAGBENCH_CACHE, else
the user's cache folder; ``kernels/``), named by a hash of its source, the flags, the compiler's
version and the CPU's features (``-march=native``), so a changed source or another machine builds
its own. Building full_model.c takes ~1 s, kinematics.c ~0.3 s. The compiled and the numpy code agree to round-off
(tests/test_kernels.py); the results say which ran (ml-joint: ``extra['kernel']``).
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import platform
import shutil
import subprocess
import tempfile
from functools import lru_cache
from pathlib import Path

import numpy as np

from ..errors import MagbenchInputError

KERNEL_ENV = "MAGBENCH_KERNEL"
CHOICES = ("auto", "c", "numpy")
CACHE_ENV = "MAGBENCH_CACHE"  # as magbench.bench.locations.cache()
FLAGS = ("-O3", "-march=native", "-fPIC", "-shared")
LIBS = ("-lm",)
BUILD_TIMEOUT_S = 120.0  # the compiler's limit for one source (~1 s here)
# ctypes signatures of each library's functions ('d': double *, 'i': int *, 'l': long long *,
# 'u': unsigned char *, 'n': int, 'f': double), and the numpy dtype of each pointer
SIGNATURES = {
    "full_model": {
        "fm_model": "nnniiddddddd",
        "fm_linearise": "nnniidndiindddddndddddd",
        "fm_transpose": "nnniidddddddd",
        "fm_turn": "nddd",
        "fm_schur": "nnddddfddd",
    },
    "kinematics": {
        "kin_shifted": "ndddldddd",
        "kin_residual": "ndddud",
    },
}
_C_TYPES = {"d": ctypes.c_double, "i": ctypes.c_int, "l": ctypes.c_longlong, "u": ctypes.c_ubyte}
_ARG = {**{k: ctypes.POINTER(v) for k, v in _C_TYPES.items()}, "n": ctypes.c_int, "f": ctypes.c_double}
_DTYPES = {np.dtype(np.float64): "d", np.dtype(np.intc): "i", np.dtype(np.longlong): "l", np.dtype(np.uint8): "u"}


def choice() -> str:
    """$MAGBENCH_KERNEL, checked (auto when unset)."""
    value = os.environ.get(KERNEL_ENV, "auto") or "auto"
    if value not in CHOICES:
        raise MagbenchInputError(f"${KERNEL_ENV}={value!r}: expected one of {', '.join(CHOICES)}")
    return value


def library(name: str) -> ctypes.CDLL | None:
    """The compiled library of magbench/models/<name>.c, or None when $MAGBENCH_KERNEL is numpy
    or (auto) it cannot be built; RuntimeError when $MAGBENCH_KERNEL=c and it cannot."""
    mode = choice()
    if mode == "numpy":
        return None
    lib, reason = _build(name)
    if lib is None and mode == "c":
        raise RuntimeError(f"${KERNEL_ENV}=c: the kernel {name}.c is not available: {reason}")
    return lib


def status(name: str) -> str:
    """'c' or 'numpy' (what library(name) gives now), for the results' records."""
    return "numpy" if library(name) is None else "c"


@lru_cache(maxsize=None)
def _build(name: str) -> tuple[ctypes.CDLL | None, str]:
    """(the loaded library, '') or (None, why not): compiled once per process and cached on disk."""
    source = Path(__file__).with_name(f"{name}.c")
    compiler = os.environ.get("CC") or "cc"
    if shutil.which(compiler) is None:
        return None, f"no C compiler ({compiler!r} is not on PATH)"
    try:
        version = subprocess.run([compiler, "--version"], capture_output=True, text=True, timeout=30).stdout
        key = "\n".join([source.read_text(), " ".join(FLAGS + LIBS), version, _cpu_features()])
        path = _folder() / f"{name}-{hashlib.sha256(key.encode()).hexdigest()[:16]}.so"
        if not path.exists():
            fd, tmp = tempfile.mkstemp(suffix=".so", dir=path.parent)  # then renamed: parallel workers
            os.close(fd)
            try:
                done = subprocess.run([compiler, *FLAGS, "-o", tmp, str(source), *LIBS], capture_output=True,
                                      text=True, timeout=BUILD_TIMEOUT_S)
                if done.returncode != 0:
                    lines = (done.stderr.strip() or "no message").splitlines()
                    return None, f"{compiler} failed on {source.name}: {lines[0]}"
                os.replace(tmp, path)
            finally:
                if os.path.exists(tmp):
                    os.remove(tmp)
        lib = ctypes.CDLL(str(path))
        for fn, sig in SIGNATURES[name].items():
            getattr(lib, fn).argtypes = [_ARG[c] for c in sig]
            getattr(lib, fn).restype = ctypes.c_int
    except (OSError, subprocess.SubprocessError) as exc:
        return None, f"{type(exc).__name__}: {exc}"
    return lib, ""


def _folder() -> Path:
    """The kernels' folder in the cache (created), or one in the temporary folder when the cache is
    not writable."""
    if os.environ.get(CACHE_ENV):
        root = Path(os.environ[CACHE_ENV])
    else:
        import platformdirs

        root = Path(platformdirs.user_cache_dir("magbench", appauthor=False))
    for folder in (root / "kernels", Path(tempfile.gettempdir()) / f"magbench-kernels-{getattr(os, 'getuid', int)()}"):
        try:
            folder.mkdir(parents=True, exist_ok=True)
            if os.access(folder, os.W_OK):
                return folder
        except OSError:
            continue
    raise OSError("no writable folder for the compiled kernels")


def _cpu_features() -> str:
    """The CPU's model and feature flags (what -march=native compiles for), else the platform."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith(("flags", "Features")):
                return line
    except OSError:
        pass
    return platform.processor() or platform.machine()


def call(lib, fn: str, *args) -> int:
    """lib.fn(*args), numpy arrays passed as pointers: each must be C-contiguous, of the dtype its
    signature names (SIGNATURES); the kernel indexes by the sizes it is given, so the caller checks
    the shapes (checked()). Returns the kernel's status: 0, or a code its source documents;
    MemoryError for 1 (its work arrays could not be allocated)."""
    for a in args:
        if isinstance(a, np.ndarray) and not (a.flags.c_contiguous and a.dtype in _DTYPES):
            raise ValueError(f"{fn}: an argument is not a contiguous float64, intc, int64 or uint8 array")
    ptr = [a.ctypes.data_as(ctypes.POINTER(_C_TYPES[_DTYPES[a.dtype]])) if isinstance(a, np.ndarray) else a
           for a in args]
    status = getattr(lib, fn)(*ptr)
    if status == 1:
        raise MemoryError(f"{fn}: the kernel's work arrays could not be allocated")
    return status


def checked(**arrays) -> list[np.ndarray]:
    """Each name=(array, shape) as a contiguous float64 array of that shape, else a one-line
    ValueError naming it (a wrong shape would make the kernel read or write out of bounds)."""
    out = []
    for name, (x, shape) in arrays.items():
        if np.shape(x) != shape:
            raise ValueError(f"the kernel's {name}: shape {np.shape(x)}, expected {shape}")
        out.append(np.ascontiguousarray(x, dtype=float))
    return out
