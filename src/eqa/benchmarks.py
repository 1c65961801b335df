"""Benchmarks behind ``eqa bench ...``; each returns one JSON-ready dict with the machine."""

from __future__ import annotations

import os
import platform
import tempfile
import time
from typing import Any


def machine() -> dict[str, Any]:
    """What the numbers were measured on."""
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return {"cpu": cpu, "cores": os.cpu_count(), "python": platform.python_version()}


def bench_houses(n: int = 767, seed: int = 0, workers: int = 2) -> dict[str, Any]:
    """Generate ``n`` houses to JSON files with ``workers`` processes; time it end to end."""
    from eqa.house.generate import generate_house, write_houses
    from eqa.house.grid import OccupancyGrid

    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        write_houses(seed, n, tmp, workers=workers, force=True)
        total = time.perf_counter() - t0
        size = sum(f.stat().st_size for f in os.scandir(tmp))
    k = min(n, 50)
    t0 = time.perf_counter()
    houses = [generate_house(seed, i) for i in range(k)]
    gen_ms = (time.perf_counter() - t0) / k * 1e3
    t0 = time.perf_counter()
    for h in houses:
        OccupancyGrid(h)
    grid_ms = (time.perf_counter() - t0) / k * 1e3
    return {
        "houses": n,
        "workers": workers,
        "seconds": round(total, 2),
        "houses_per_second": round(n / total, 1),
        "single_process_ms_per_house": round(gen_ms, 1),
        "occupancy_grid_ms_per_house": round(grid_ms, 1),
        "json_kb_per_house": round(size / n / 1024, 1),
        "target_seconds": 60,
        "machine": machine(),
    }
