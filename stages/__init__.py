"""GraspSense stages: one module per pipeline stage (order in stages/pipeline.py) plus the workflow
core (workflow.py, store.py) and the command line (cli.py, task.py).

Importing the package pins torch's CPU kernels (:func:`pin_cpu_kernels`) before any stage loads torch.
"""

import os
import platform
from pathlib import Path

#: Environment settings that fix the code path of torch's CPU kernels on an x86-64 CPU with AVX2 and
#: FMA. The candidates' optimisation is chaotic in its floating point, and by default both its ATen
#: kernels and Intel MKL (torch's BLAS) pick their code path from the CPU: on one machine,
#: ATEN_CPU_CAPABILITY=default or MKL_CBWR=COMPATIBLE each gave other grasps. A value already set in
#: the environment is kept.
PINNED_KERNELS = {"ATEN_CPU_CAPABILITY": "avx2", "MKL_CBWR": "AVX2"}


def kernels_pinnable() -> bool:
    """Whether :data:`PINNED_KERNELS` applies here: an x86-64 CPU with AVX2 and FMA."""
    return platform.machine().lower() in ("x86_64", "amd64") and _cpu_has("avx2", "fma")


def pin_cpu_kernels() -> None:
    """Set :data:`PINNED_KERNELS` (unless already set) where :func:`kernels_pinnable`. Takes effect
    only if torch is not loaded yet."""
    if kernels_pinnable():
        for name, value in PINNED_KERNELS.items():
            os.environ.setdefault(name, value)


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


def _cpu_has(*flags: str) -> bool:
    present = set((cpuinfo_field("flags") or "").split())
    return all(flag in present for flag in flags)


pin_cpu_kernels()
