"""This machine's CPUs: how many this process may use (the default count of threads and workers), and their model."""

from __future__ import annotations

import os
import platform


def available_cpus() -> int:
    """CPUs this process may run on (its affinity mask on Linux): the default count of threads and workers."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def cpu_model() -> str:
    """The CPU's model name (Linux: /proc/cpuinfo), else what the platform says: a forward's last bits depend on it."""
    return _cpuinfo("model name") or platform.processor() or platform.machine()


def cpu_vendor() -> str:
    """The CPU's vendor (Linux: /proc/cpuinfo's ``GenuineIntel``, ``AuthenticAMD``), else what the platform says."""
    return _cpuinfo("vendor_id") or platform.processor() or platform.machine()


def _cpuinfo(field: str) -> str | None:
    """The first value of `field` in /proc/cpuinfo; None where there is none (not Linux, or no such line)."""
    try:
        with open("/proc/cpuinfo") as f:
            return next((line.split(":", 1)[1].strip() for line in f if line.split(":", 1)[0].strip() == field), None)
    except OSError:
        return None
