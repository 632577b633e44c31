"""GraspSense stages: one module per pipeline stage (order in stages/pipeline.py) plus the workflow
core (workflow.py, store.py) and the command line (cli.py, task.py).

Importing the package pins the CPU code paths of torch and numpy (:func:`pin_cpu_kernels`) before any
stage loads either.
"""

import os
import platform
import sys
import warnings
from pathlib import Path

#: Environment settings that fix the code path of torch's and numpy's CPU kernels on an x86-64 CPU
#: with AVX2 and FMA, so that an AVX-512 machine computes what an AVX2 one does. The candidates'
#: optimisation is chaotic in its floating point, and by default torch's ATen kernels, Intel MKL
#: (torch's BLAS) and numpy's SIMD loops each pick their code path from the CPU: on one machine,
#: ATEN_CPU_CAPABILITY=default or MKL_CBWR=COMPATIBLE each gave other grasps; on an AVX-512 one,
#: numpy's AVX-512 loops (the dispatch targets X86_V4, AVX512_ICL and AVX512_SPR of numpy >= 2.4)
#: changed the force map's last bits and so the candidates. A value already set in the environment
#: is kept.
PINNED_KERNELS = {"ATEN_CPU_CAPABILITY": "avx2", "MKL_CBWR": "AVX2",
                  "NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL AVX512_SPR"}

#: The library each :data:`PINNED_KERNELS` variable steers; it reads the variable once, as it loads.
PINNED_LIBRARY = {"ATEN_CPU_CAPABILITY": "torch", "MKL_CBWR": "torch", "NPY_DISABLE_CPU_FEATURES": "numpy"}


def kernels_pinnable() -> bool:
    """Whether :data:`PINNED_KERNELS` applies here: an x86-64 CPU with AVX2 and FMA."""
    return platform.machine().lower() in ("x86_64", "amd64") and _cpu_has("avx2", "fma")


def pin_cpu_kernels() -> None:
    """Set :data:`PINNED_KERNELS` (unless already set) where :func:`kernels_pinnable`. Takes effect
    only for a library not loaded yet (torch, numpy): for one already loaded it warns, since that
    library then runs the CPU's own code path and its results may differ from other machines'."""
    if not kernels_pinnable():
        return
    unset = [name for name in PINNED_KERNELS if name not in os.environ]
    for name in unset:
        os.environ[name] = PINNED_KERNELS[name]
    too_late = sorted({PINNED_LIBRARY[name] for name in unset if PINNED_LIBRARY[name] in sys.modules})
    if too_late:
        its = "its CPU code path is" if len(too_late) == 1 else "their CPU code paths are"
        warnings.warn(f"stages was imported after {' and '.join(too_late)}: {its} not pinned, so "
                      "results may differ in the last bits from other machines' (import stages first)",
                      RuntimeWarning, stacklevel=2)


def kernel_settings() -> dict[str, str]:
    """The :data:`PINNED_KERNELS` variables in force (pinned here or set by the user)."""
    return {name: os.environ[name] for name in PINNED_KERNELS if name in os.environ}


def cpuinfo_field(name: str) -> str | None:
    """The value of the first ``name`` line of /proc/cpuinfo (e.g. "model name", "flags"); None
    where there is no such file or line."""
    try:
        lines = Path("/proc/cpuinfo").read_text().splitlines()
    except OSError:
        return None
    for line in lines:
        key, _, value = line.partition(":")
        if key.strip() == name:
            return value.strip()
    return None


def cpu_vector_extension() -> str | None:
    """The widest x86 vector extension in the CPU's flags ("avx512f", "avx2", "avx", "sse4_2"), for
    the platform record: two CPUs of one model name may differ in it. None where /proc/cpuinfo
    names none of them (another architecture, another OS)."""
    return next((flag for flag in ("avx512f", "avx2", "avx", "sse4_2") if _cpu_has(flag)), None)


def _cpu_has(*flags: str) -> bool:
    present = set((cpuinfo_field("flags") or "").split())
    return all(flag in present for flag in flags)


pin_cpu_kernels()
