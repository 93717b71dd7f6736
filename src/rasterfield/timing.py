"""Wall time and peak memory per stage, for the build, mesh and compare reports."""

from __future__ import annotations

import logging
import resource
import time
from contextlib import contextmanager
from dataclasses import dataclass, field

log = logging.getLogger("rasterfield")


def peak_memory() -> int:
    """Peak resident memory of this process so far (bytes)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


@dataclass
class Timings:
    """Wall time (s) and peak memory so far (bytes) per stage, logged as each stage ends."""

    stages: dict = field(default_factory=dict)
    peaks: dict = field(default_factory=dict)

    @contextmanager
    def stage(self, name: str):
        log.info("%s ...", name)
        t0 = time.perf_counter()
        yield
        dt = time.perf_counter() - t0
        self.stages[name] = self.stages.get(name, 0.0) + dt
        self.peaks[name] = peak_memory()
        log.info("%s done in %.2f s (peak memory so far %.0f MiB)", name, dt,
                 self.peaks[name] / 2**20)


def format_timings(report: dict) -> list[str]:
    """The closing lines of a build or mesh report: time per stage, total time, peak memory."""
    return ["time per stage (s): " + ", ".join(
                f"{k} {v:.2f}" for k, v in report["timings_s"].items()),
            f"total {report['total_s']:.1f} s, peak memory "
            f"{report['peak_memory_bytes'] / 2**20:.0f} MiB"]
