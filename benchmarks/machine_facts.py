"""The machine facts every benchmark's JSON carries: CPU model and the flags that matter, cores, load, versions.

Speeds on the project's shared machines are only comparable as ratios measured in the same run; these facts say
which machine and how busy it was. Import it from a benchmark script (`from machine_facts import machine`): the
scripts run as `python benchmarks/NAME.py`, so this folder is on `sys.path`.
"""

from __future__ import annotations

import os
import platform
import subprocess


def cpu_facts() -> dict:
    """`lscpu`'s model name and flags, and those that decide bf16 on CPU (avx512_bf16, amx_*: none, no bf16)."""
    try:
        text = subprocess.run(["lscpu"], capture_output=True, text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        return {"model": platform.processor() or "unknown"}
    fields = dict(line.split(":", 1) for line in text.splitlines() if ":" in line)
    flags = fields.get("Flags", "").split()
    return {
        "model": fields.get("Model name", "").strip(),
        "bf16_flags": [f for f in flags if f == "avx512_bf16" or f.startswith("amx")],
        "avx512f": "avx512f" in flags,
        "avx2": "avx2" in flags,
    }


def machine() -> dict:
    """CPU facts, core count, 1/5/15-minute load average now, Python, torch and numpy versions."""
    import numpy as np
    import torch

    return {
        "cpu": cpu_facts(),
        "cpu_count": os.cpu_count(),
        "load_average_1_5_15": list(os.getloadavg()),
        "platform": platform.platform(),
        "python": platform.python_version(),
        "torch": torch.__version__,
        "numpy": np.__version__,
    }
