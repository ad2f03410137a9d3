"""Machine description printed by every benchmark (timings mean nothing without it)."""

from __future__ import annotations

import os
import platform

import torch


def cpu_model() -> str:
    """The CPU model name from /proc/cpuinfo, else what ``platform`` knows."""
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def describe() -> str:
    """One line: platform, CPU, core count, Python, torch and its thread count, load average."""
    load = os.getloadavg() if hasattr(os, "getloadavg") else ()
    return (
        f"{platform.platform()} | {cpu_model()} | {os.cpu_count()} logical CPUs | "
        f"python {platform.python_version()} | torch {torch.__version__} "
        f"({torch.get_num_threads()} threads) | load average "
        f"{', '.join(f'{x:.2f}' for x in load) or '?'}"
    )
