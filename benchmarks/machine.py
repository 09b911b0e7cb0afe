"""The machine a benchmark ran on, recorded beside its figures: timings from one CPU say little of another's."""
from __future__ import annotations

import os
import platform


def cpu_name() -> str:
    """The CPU's model name (/proc/cpuinfo; the processor string elsewhere), or "unknown"."""
    try:
        with open("/proc/cpuinfo") as f:
            return next(ln.split(":", 1)[1].strip() for ln in f if ln.startswith("model name"))
    except (OSError, StopIteration):
        return platform.processor() or "unknown"


def machine() -> dict:
    """CPU, core count and platform, as every results file records them."""
    return {"cpu": cpu_name(), "cores": os.cpu_count(), "platform": platform.platform()}
