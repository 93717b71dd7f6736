"""A fresh install's first run against a warm one: whole `rasterfield demo` and `rasterfield build`
processes with an empty numba cache (what a pip install leaves: it cannot fill numba's cache)
and again with the cache that first run filled; plus `python -c "import rasterfield"`, and the
first call of each numba kernel in a fresh process, cold and warm, to show where the difference
goes.

Target (issue 10): cold <= 2x warm for `rasterfield demo`. Each repeat takes a new empty
``NUMBA_CACHE_DIR`` and a new output folder per run; the table gives the smallest reading of the
repeats (the machine is shared: the fastest run is the one least disturbed by other work), wall
and CPU time apart. CPU time (user + system, both cores) moves less with other work.

    python benchmarks/bench_startup.py [--repeats 2]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from importlib import resources
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from common import machine, table, timed_process  # noqa: E402

# First call of each numba kernel, timed inside the child; printed as seconds on the last line.
KERNELS = {
    "distance transform (_fh.edt, with features)": """
import numpy as np
from rasterfield import _fh
mask = np.zeros((64, 64), bool); mask[3, 5] = True
t = time.perf_counter(); _fh.edt(mask); _fh.edt(mask, features=True)""",
    "gradation scan (_gradation)": """
import numpy as np
from rasterfield import _gradation
h = np.ones((64, 64), np.float32)
t = time.perf_counter(); _gradation.limit_gradation(h, 0.1)""",
    "coastline coarsening (geometry._coarsen_kernel)": """
import numpy as np
from rasterfield import geometry
xy = np.random.default_rng(0).random((100, 2))
t = time.perf_counter(); geometry.coarsen_line(xy, np.full(100, 0.1))""",
    "writers: .pos quadtree and GeoTIFF overviews (io._kernels)": """
import numpy as np
from rasterfield.io import geotiff, pos
v = np.ones((64, 64)); x = np.arange(64.0)
t = time.perf_counter(); pos._quadtree(v, x, x, 0.01); geotiff._halve(v, v > 1)""",
}


def run(args, cache: Path) -> tuple[float, float]:
    """Wall and CPU (user + system) seconds of one whole process ``python args...`` with
    ``NUMBA_CACHE_DIR=cache``. CPU time is less disturbed by other work on a shared machine."""
    seconds, cpu, _, _ = timed_process([sys.executable, *args], {"NUMBA_CACHE_DIR": str(cache)})
    return seconds, cpu


def kernel_first_call(code: str, cache: Path) -> tuple[float]:
    """Seconds of a kernel's first call in a fresh process (compiling it, or loading the cache)."""
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache))
    out = subprocess.run([sys.executable, "-c", "import time\n" + code.strip()
                          + "\nprint(time.perf_counter() - t)"],
                         check=True, env=env, capture_output=True, text=True)
    return (float(out.stdout.split()[-1]),)


def cold_and_warm(measure, repeats: int):
    """Smallest cold (empty cache) and warm (the cache the cold run filled) readings of
    ``measure(cache, tag)``, a tuple of seconds, over ``repeats`` fresh caches, item by item."""
    cold, warm = [], []
    for r in range(repeats):
        with tempfile.TemporaryDirectory(prefix="numba-cache-") as cache:
            cold.append(measure(Path(cache), f"cold{r}"))
            warm.append(measure(Path(cache), f"warm{r}"))
    return tuple(map(min, zip(*cold))), tuple(map(min, zip(*warm)))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=2)
    args = ap.parse_args()
    print(machine())
    rows = []
    with tempfile.TemporaryDirectory(prefix="bench-startup-") as tmp, \
            resources.as_file(resources.files("rasterfield") / "data" / "demo.toml") as cfg:
        out = Path(tmp)
        commands = [
            ("rasterfield demo", ["-m", "rasterfield.cli", "demo", "--out"], " (target <= 2x)"),
            ("rasterfield build (demo config)",
             ["-m", "rasterfield.cli", "build", str(cfg), "--out"], ""),
        ]
        for k, (name, command, target) in enumerate(commands):
            cold, warm = cold_and_warm(
                lambda cache, tag, command=command, k=k: run(
                    [*command, str(out / f"out{k}-{tag}")], cache),
                args.repeats)
            rows.append([name, f"{cold[0]:.2f}", f"{warm[0]:.2f}",
                         f"{cold[0] / warm[0]:.2f}x{target}",
                         f"{cold[1]:.2f} / {warm[1]:.2f} ({cold[1] / warm[1]:.2f}x)"])
        for name, code in KERNELS.items():
            (cold,), (warm,) = cold_and_warm(
                lambda cache, tag, code=code: kernel_first_call(code, cache), args.repeats)
            rows.append([f"first call: {name}", f"{cold:.2f}", f"{warm:.2f}",
                         f"{cold - warm:+.2f} s compiling", ""])
        empty = Path(tmp) / "no-cache-needed"
        python = min(run(["-c", "pass"], empty)[0] for _ in range(3))
        imported = min(run(["-c", "import rasterfield"], empty)[0] for _ in range(3))
        numba = subprocess.run([sys.executable, "-c", "import sys, rasterfield; "
                                "print('numba' in sys.modules)"],
                               check=True, capture_output=True, text=True).stdout.strip()
    print(table(["process / call", "cold s", "warm s", "ratio", "CPU s cold / warm"], rows))
    print(f'python -c "import rasterfield": {imported:.2f} s (python -c pass: {python:.2f} s); '
          f"numba imported: {numba}")


if __name__ == "__main__":
    main()
