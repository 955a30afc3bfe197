"""Which arithmetic a run used, and the reproducible mode that makes it the same on every x86-64 CPU.

Why results differ between machines: the same float32 computation takes different code paths on
different CPUs, and the last bits of a result change with the path (a sum in another order, an
``exp`` approximated another way); one flipped bit flips a sampled action, and from there two
curves part. Measured on an AMD EPYC (AVX2, no AVX-512) against curves recorded on an Intel Xeon
(AVX-512), with torch 2.13.0 (MKL 2024.2) and numpy 2.4, PPO on Catch, 2 updates of 10 seeds:

- torch's vectorized kernels are compiled once per CPU capability (``DEFAULT``, ``AVX2``,
  ``AVX512``) and picked at run time (``torch.backends.cpu.get_cpu_capability()``); on one machine
  ``ATEN_CPU_CAPABILITY=default`` already gives other bits than ``AVX2``;
- MKL's matrix products pick a code branch per CPU: on Intel the widest ISA, on AMD its own
  "AUTO" dispatch. Its conditional numerical reproducibility (``MKL_CBWR``) pins the branch, but
  on this AMD machine ``MKL_CBWR=AVX2`` (and ``AVX512``) is silently taken as ``AUTO``
  (``mkl_serv_cbwr_get`` reports branch 2): only ``COMPATIBLE`` (SSE2, the branch Intel
  documents for Intel and compatible processors alike) is the same branch everywhere;
- numpy dispatches its loops (the tasks' physics) to AVX-512 where the CPU has it.

The **reproducible mode** (``EBO_BENCH_REPRODUCIBLE=1`` in the environment of the process, read
when ``ebo_bench`` is imported, before torch and numpy load) pins all three:
``ATEN_CPU_CAPABILITY=avx2``, ``MKL_CBWR=COMPATIBLE`` and numpy's AVX-512 targets disabled, with
one torch thread as ever. It needs a CPU with AVX2 (every x86-64 CPU since 2013-2015) and costs
speed (the README's reproducibility section has the measured cost). Without it (``native``, the
default) a run is exact only on a machine that takes the same code paths; every job records its
CPU model, torch's CPU capability and the numerics in force (``platform()``), so a result says
where it is exact.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import platform as _platform
import sys
from pathlib import Path
from typing import Any

SWITCH = "EBO_BENCH_REPRODUCIBLE"
# numpy >= 2.4 names its x86 dispatch targets by microarchitecture level; X86_V4 is AVX-512.
NUMPY_AVX512_TARGETS = "X86_V4 AVX512_ICL AVX512_SPR"
REPRODUCIBLE_ENVIRONMENT = {
    "ATEN_CPU_CAPABILITY": "avx2",
    "MKL_CBWR": "COMPATIBLE",
    "NPY_DISABLE_CPU_FEATURES": NUMPY_AVX512_TARGETS,
}
# mkl_cbwr.h: the values mkl_cbwr_get(MKL_CBWR_BRANCH) returns.
MKL_BRANCHES = {0: "OFF", 1: "BRANCH_OFF", 2: "AUTO", 3: "COMPATIBLE", 4: "SSE2", 6: "SSSE3", 7: "SSE4_1",
                8: "SSE4_2", 9: "AVX", 10: "AVX2", 11: "AVX512_MIC", 12: "AVX512", 13: "AVX512_MIC_E1",
                14: "AVX512_E1"}
_MKL_CBWR_BRANCH = 1


class NumericsError(ValueError):
    """The reproducible mode was asked for but is not in force in this process (a ``ValueError``:
    commands report it on one line, as any bad setting)."""


def requested(environ: Any = None) -> bool:
    """Whether ``EBO_BENCH_REPRODUCIBLE`` asks for the reproducible mode (``1``/``true``/``yes``);
    a ``ValueError`` names any other value."""
    value = (os.environ if environ is None else environ).get(SWITCH, "").strip().lower()
    if value in ("", "0", "false", "no"):
        return False
    if value in ("1", "true", "yes"):
        return True
    raise ValueError(f"{SWITCH}={value!r}: valid values are 1, true, yes (reproducible) or 0, false, no, unset")


def apply_environment() -> None:
    """Put the reproducible mode's variables into ``os.environ`` when it is requested. Called by
    ``import ebo_bench`` first thing: the variables only act if torch and numpy load after it.
    A variable the user set to something else is overwritten: the mode is all three or nothing."""
    try:
        wanted = requested()
    except ValueError:
        return  # reported by check() where a command can say so on one line
    if wanted:
        os.environ.update(REPRODUCIBLE_ENVIRONMENT)


def mkl_branch() -> str | None:
    """MKL's code branch in force (``BRANCH_OFF`` = MKL's own dispatch, ``COMPATIBLE``, ...), or None
    where torch has no MKL in it."""
    get = _mkl_function("mkl_serv_cbwr_get")
    if get is None:
        return None
    get.argtypes, get.restype = [ctypes.c_int], ctypes.c_int
    code = int(get(_MKL_CBWR_BRANCH))
    return MKL_BRANCHES.get(code, str(code))


def mkl_auto_branch() -> str | None:
    """The branch MKL would pick for this CPU by itself (``AUTO`` on a non-Intel CPU)."""
    get = _mkl_function("mkl_serv_cbwr_get_auto_branch")
    if get is None:
        return None
    get.restype = ctypes.c_int
    code = int(get())
    return MKL_BRANCHES.get(code, str(code))


def _mkl_function(name: str) -> Any:
    import torch

    library = Path(torch.__file__).parent / "lib" / ("libtorch_cpu.so" if sys.platform.startswith("linux") else "")
    if not library.is_file():
        return None
    with contextlib.suppress(OSError, AttributeError):
        return getattr(ctypes.CDLL(str(library)), name)
    return None


def numpy_simd() -> list[str]:
    """numpy's dispatch targets in force on this CPU (e.g. ``['X86_V3']``, or with AVX-512 ``X86_V4``)."""
    with contextlib.suppress(ImportError, AttributeError):
        from numpy._core import _multiarray_umath as umath

        return [t for t in umath.__cpu_dispatch__ if umath.__cpu_features__.get(t)]
    return []


def cpu_model() -> str:
    """The CPU's model name as the OS reports it (``/proc/cpuinfo`` on Linux)."""
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    return _platform.processor() or _platform.machine()


def in_force() -> bool:
    """Whether this process computes in the reproducible mode: torch on its AVX2 kernels, MKL on the
    COMPATIBLE branch and numpy without AVX-512 (whatever asked for it)."""
    import torch

    return (torch.backends.cpu.get_cpu_capability() == "AVX2" and mkl_branch() in ("COMPATIBLE", None)
            and not any(t in NUMPY_AVX512_TARGETS.split() for t in numpy_simd()))


def check() -> None:
    """Refuse to go on when the reproducible mode was asked for and is not in force (torch or numpy
    was imported before ``ebo_bench``, or the CPU lacks AVX2): a run would be recorded as exact
    everywhere and not be."""
    import torch

    if not requested():
        return
    if not in_force():
        raise NumericsError(
            f"{SWITCH}=1 asks for the reproducible mode, but this process computes with torch's "
            f"{torch.backends.cpu.get_cpu_capability()} kernels, MKL branch {mkl_branch()} and numpy targets "
            f"{numpy_simd()} (needs AVX2, COMPATIBLE, no X86_V4): set {SWITCH}=1 before Python starts "
            "(torch and numpy read their settings when they load), on a CPU with AVX2")


def platform() -> dict[str, Any]:
    """What a result's bits depend on, recorded with every job: CPU model, torch's CPU capability,
    and the numerics (``reproducible`` or ``native``, MKL's branch, numpy's dispatch targets)."""
    import torch

    return {
        "cpu_model": cpu_model(),
        "cpu_capability": torch.backends.cpu.get_cpu_capability(),
        "numerics": {"mode": "reproducible" if in_force() else "native",
                     "mkl_branch": mkl_branch(), "numpy_simd": numpy_simd()},
    }
