"""The compiled inner loop (_core.c) through ctypes: the install builds it as the extension
`imulab.fusion._core`; a checkout that was not installed (PYTHONPATH only) gets it compiled
once by gcc into the user's cache."""

from __future__ import annotations

import ctypes
import hashlib
import importlib.util
import os
import subprocess
import tempfile
from functools import cache
from pathlib import Path

SOURCE = Path(__file__).with_name("_core.c")
_D = ctypes.POINTER(ctypes.c_double)


class CoreUnavailable(RuntimeError):
    """Neither the installed extension nor a compiler to build it."""


def _installed() -> Path | None:
    spec = importlib.util.find_spec("imulab.fusion._core")
    if spec is None or spec.origin is None:
        return None
    built = Path(spec.origin)
    # an editable install's extension may be older than the source beside it
    if SOURCE.exists() and built.stat().st_mtime < SOURCE.stat().st_mtime:
        return None
    return built


def _compiled() -> Path:
    source = SOURCE.read_bytes()
    digest = hashlib.sha256(source).hexdigest()[:16]
    cache_dir = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "imulab"
    target = cache_dir / f"fusion_core_{digest}.so"
    if target.exists():
        return target
    cache_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.NamedTemporaryFile(dir=cache_dir, suffix=".so", delete=False) as tmp:
        partial = Path(tmp.name)
    cc = os.environ.get("CC", "gcc")
    cmd = [cc, "-O2", "-shared", "-fPIC", "-o", str(partial), str(SOURCE), "-lm"]
    try:
        subprocess.run(cmd, check=True, capture_output=True)
    except (OSError, subprocess.CalledProcessError) as exc:
        partial.unlink(missing_ok=True)
        raise CoreUnavailable(
            f"the fusion core is not built and {cc} could not build it: run `make install`"
        ) from exc
    partial.replace(target)  # atomic: a concurrent build never loads half a file
    return target


@cache
def library() -> ctypes.CDLL:
    """The loaded core, its functions typed."""
    lib = ctypes.CDLL(str(_installed() or _compiled()))
    lib.imulab_fusion_n_params.restype = ctypes.c_int
    lib.imulab_fusion_state_size.restype = ctypes.c_size_t
    lib.imulab_fusion_step.restype = ctypes.c_int
    lib.imulab_fusion_step.argtypes = [ctypes.c_void_p, _D, _D, _D, _D, ctypes.c_double, _D, _D]
    lib.imulab_fusion_bias.restype = None
    lib.imulab_fusion_bias.argtypes = [ctypes.c_void_p, _D]
    lib.imulab_fusion_run.restype = None
    lib.imulab_fusion_run.argtypes = [
        ctypes.c_void_p,
        _D,
        ctypes.c_long,
        _D,
        _D,
        _D,
        _D,
        _D,
        _D,
        ctypes.POINTER(ctypes.c_int),
    ]
    return lib
