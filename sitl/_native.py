"""The plant's optional C kernel (``sitl/_rk4_rigid.c``): built on first use, loaded with ctypes.

The rigid model's RK4 step is ~35 % of an in-process lockstep step in Python; in C it is ~0.1 µs.
The C code repeats the Python arithmetic term by term and is compiled without floating-point
contraction or fast-math, so a flight is bit-identical either way (tests/sitl/test_plant.py).

Built with the system C compiler (``$CC``, Python's own ``CC`` or ``cc``) into ``sitl/__pycache__/``
(or ``~/.cache/asmc-quad/`` where that is read-only) under a name that holds a hash of the source
and flags (several processes building at once each write a temporary file and rename it); a
build takes ~0.5 s, once. No compiler, a failed build or ``ASMC_PLANT_NATIVE=0`` in the environment:
:func:`load` returns None and the plant steps in Python (:data:`BACKEND` says which).
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import platform
import shutil
import subprocess
import sys
import sysconfig
import tempfile
from pathlib import Path

_SRC = Path(__file__).with_name("_rk4_rigid.c")
_FLAGS = ("-O2", "-fPIC", "-shared", "-ffp-contract=off", "-fno-fast-math", "-std=c99")
_kernel = None
_tried = False
BACKEND = "python"


def _build() -> Path | None:
    src = _SRC.read_bytes()
    cc = os.environ.get("CC") or sysconfig.get_config_var("CC") or "cc"
    cc = cc.split()[0]
    if shutil.which(cc) is None:
        cc = "cc"
        if shutil.which(cc) is None:
            return None
    key = " ".join((cc, *_FLAGS, platform.machine(), sys.platform))  # a build per machine kind
    tag = hashlib.sha256(src + key.encode()).hexdigest()[:16]
    cache = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "asmc-quad"
    for out_dir in (_SRC.parent / "__pycache__", cache):  # the second where the package is read-only
        lib = out_dir / f"_rk4_rigid.{tag}.so"
        if lib.exists():
            return lib
        try:
            out_dir.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(suffix=".so", dir=out_dir)
            os.close(fd)
        except OSError:
            continue
        try:
            r = subprocess.run([cc, *_FLAGS, "-o", tmp, str(_SRC), "-lm"], capture_output=True, timeout=60)
            if r.returncode != 0:
                return None
            os.replace(tmp, lib)
            return lib
        except (OSError, subprocess.SubprocessError):
            return None
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)
    return None


def load():
    """The C function ``rk4_rigid_steps``, or None (see the module docstring). It has no argtypes
    (a call costs half as much without their conversion): pass five ``ctypes.c_double`` arrays
    (or pointers) as x, k, ext, cmd, accel, ``h`` as a ``ctypes.c_double`` and ``n`` as an int."""
    global _kernel, _tried, BACKEND
    if _tried:
        return _kernel
    _tried = True
    if os.environ.get("ASMC_PLANT_NATIVE", "1") == "0":
        return None
    try:
        lib = _build()
    except Exception:  # noqa: BLE001 - no source file, no home directory, ...: the Python step
        return None
    if lib is None:
        return None
    try:
        fn = ctypes.CDLL(str(lib)).rk4_rigid_steps
    except OSError:
        return None
    fn.restype = ctypes.c_int
    _kernel = fn
    BACKEND = "c"
    return fn
