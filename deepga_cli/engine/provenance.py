"""What produced a run, for its config.json: the command line, deepga's and the libraries' versions, the platform
and the CPU (a CPU forward's last bits are its BLAS kernels', which differ between kinds of CPU)."""

from __future__ import annotations

import platform
import shlex
import sys
from importlib import metadata

from deepga_cli import __version__
from deepga_cli.genome.cpus import cpu_model

# Distributions whose versions decide a run's numbers (forward bits, emulator, physics, cluster).
LIBRARIES = ("torch", "numpy", "gymnasium", "ale-py", "mujoco", "ray")


def versions() -> dict[str, str | None]:
    """Installed version of each of `LIBRARIES` (None when not installed), read without importing them."""
    out = {}
    for name in LIBRARIES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


def describe(argv: list[str] | None = None) -> dict:
    """The provenance block of config.json: command, deepga version, library versions, Python, platform, CPU."""
    argv = list(sys.argv if argv is None else argv)
    if argv and argv[0].endswith(("__main__.py", "deepga")):
        argv[0] = "deepga"
    return {
        "command": shlex.join(argv),
        "deepga": __version__,
        "versions": versions(),
        "python": platform.python_version(),
        "platform": platform.platform(),
        "machine": platform.machine(),
        "cpu": cpu_model(),
    }
