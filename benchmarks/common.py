"""Shared benchmark helpers: the machine line, memory readings, child processes, tables."""

from __future__ import annotations

import json
import os
import platform
import resource
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyogrio
import shapely


def machine() -> str:
    """One line naming the machine the numbers come from."""
    mem = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**30
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next(line.split(":", 1)[1].strip() for line in f if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    return (f"{platform.node()}: {cpu}, {os.cpu_count()} cpus, {mem:.1f} GiB RAM, "
            f"{platform.system()} {platform.release()}, Python {platform.python_version()}")


def rss() -> int:
    """Current resident memory of this process (bytes)."""
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


def peak_rss() -> int:
    """Peak resident memory of this process so far (bytes)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def timed_process(cmd, env=None) -> tuple[float, float, int, str]:
    """Run a whole process: its wall time (s), CPU time (user + system, s), peak resident
    memory (bytes) and standard output. The output goes through temporary files (no pipe can
    fill and stall it) and the process's own resource usage is read as it is reaped
    (``os.wait4``). ``env``: variables set on top of this process's. RuntimeError with its
    standard error when it fails."""
    import tempfile
    import time

    with tempfile.TemporaryFile() as out, tempfile.TemporaryFile() as err:
        t0 = time.perf_counter()
        p = subprocess.Popen(cmd, env={**os.environ, **(env or {})}, stdout=out, stderr=err)
        _, status, usage = os.wait4(p.pid, 0)
        seconds = time.perf_counter() - t0
        out.seek(0)
        err.seek(0)
        if os.waitstatus_to_exitcode(status):
            raise RuntimeError(f"{cmd} failed:\n{err.read().decode()}")
        return (seconds, usage.ru_utime + usage.ru_stime, usage.ru_maxrss * 1024,
                out.read().decode())


def in_child(module: str, *args) -> dict:
    """Run ``python -m <module> --child args...`` and return the JSON it prints last, so that
    each measurement has a fresh process and its own peak memory."""
    out = subprocess.run([sys.executable, module, "--child", *map(str, args)],
                         check=True, capture_output=True, text=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def table(headers, rows) -> str:
    """A Markdown table."""
    lines = ["| " + " | ".join(headers) + " |", "|" + "---|" * len(headers)]
    lines += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(lines)


def write_scene(folder: Path, n: int, k: int, seed=0, res=10.0, gap=0.15, wave=0.03,
                islands_from=0.55, group_from=0.5, coast_size_min=20.0,
                finest: float | None = None) -> Path:
    """A synthetic archipelago on an n x n grid of ``res`` cells: two wavy coasts (at 0.30 and
    0.30 + ``gap`` of the side, amplitude ``wave``) facing each other across a strait, and ``k``
    random islands north of ``islands_from``; those north of ``group_from`` form the group set
    (the others are rocks in no set). Writes scene.gpkg and scene.toml (proximity + strait +
    group) into ``folder`` and returns the config path. ``finest``: ``[grid] finest`` (default:
    the project's, nesting on)."""
    rng = np.random.default_rng(seed)
    size = n * res
    x = np.linspace(-0.1 * size, 1.1 * size, 2000)
    south = np.column_stack([x, 0.30 * size + wave * size * np.sin(x / size * 9)])
    north = np.column_stack([x, (0.30 + gap) * size + wave * size * np.cos(x / size * 7)])
    geoms = [shapely.LineString(south), shapely.LineString(north)]
    names = ["south", "north"]
    centres = rng.uniform([0.05 * size, islands_from * size], [0.95 * size, 0.95 * size], (k, 2))
    radii = rng.uniform(20, 400, k)
    islands = shapely.buffer(shapely.points(centres), radii, quad_segs=8)
    islands = [g for g in shapely.get_parts(shapely.union_all(islands))]
    geoms += islands
    names += [f"island{j}" for j in range(len(islands))]
    path = folder / "scene.gpkg"
    pyogrio.raw.write(str(path), shapely.to_wkb(np.array(geoms, dtype=object)),
                      [np.array(names, dtype=object)], fields=["name"], crs="EPSG:32634",
                      driver="GPKG", geometry_type="Unknown")
    cfg = folder / "scene.toml"
    cfg.write_text(f"""
[grid]
crs = "EPSG:32634"
bounds = [0.0, 0.0, {size}, {size}]
resolution = {res}
{f"finest = {finest}" if finest else ""}

[coastlines]
path = "scene.gpkg"
id = "name"

[sets.port]
ids = ["south"]
[sets.starboard]
ids = ["north"]
[sets.islands]
within = [0.0, {group_from * size}, {size}, {size}]

[[fields]]
name = "coast"
criterion = "proximity"
f_min = 0.0
f_max = 2000.0
size_min = {coast_size_min}
size_max = 1000.0

[[fields]]
name = "strait"
criterion = "strait"
port = "port"
starboard = "starboard"
n = 10
f_min = 0.0
f_max = 200.0
size_min = 0.0
size_max = 1000.0

[[fields]]
name = "islands"
criterion = "group"
set = "islands"
n = 5
f_min = 0.0
f_max = 200.0
size_min = 0.0
size_max = 1000.0
""")
    return cfg
