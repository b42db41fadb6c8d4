"""What the benchmarks and studies print about the machine they ran on (tools only)."""

from __future__ import annotations

import os
import platform
import time


def cpu_model() -> str:
    """The CPU model from /proc/cpuinfo (or the platform's processor name)."""
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def machine_line() -> str:
    """One line for a study's report: cores, CPU model, Python version and the UTC date and time."""
    date = time.strftime("%a %b %e %H:%M:%S UTC %Y", time.gmtime())
    return f"{os.cpu_count()} cores, {cpu_model()}, Python {platform.python_version()}, {date}"
