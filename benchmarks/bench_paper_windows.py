"""The paper's three domains (examples/paper.py) at N = 20: work cells and build time with the
full halo (before: ``RASTERFIELD_FULL_HALO=1``) and with per-field windows (after), each build in
its own process, without the figure.

    python benchmarks/bench_paper_windows.py
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
sys.path.insert(0, str(Path(__file__).parents[1] / "examples"))
from common import machine, table  # noqa: E402

BUILD = ("import sys; from rasterfield.config import load_config; "
         "from rasterfield.pipeline import build; "
         "build(load_config(sys.argv[1]), sys.argv[2], plot=False)")


def main():
    import paper

    out = Path(__file__).parent / "out" / "paper_windows"
    rows = []
    for key, domain in paper.DOMAINS.items():
        folder = out / key
        folder.mkdir(parents=True, exist_ok=True)
        cfg = folder / "config.toml"
        cfg.write_text(paper.config_text(domain, 20))
        r = {}
        for label, env in (("before", {"RASTERFIELD_FULL_HALO": "1"}), ("after", {})):
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-c", BUILD, str(cfg), str(folder / label)],
                           check=True, env={**os.environ, **env})
            r[label] = (time.perf_counter() - t0,
                        json.loads((folder / label / "build.json").read_text()))
        cells = r["after"][1]["cells"]
        for label, (seconds, report) in r.items():
            d = report["work_cells_detail"]
            rows.append([key, f"{cells / 1e6:.1f} M", label,
                         f"{report['work_cells'] / 1e6:.1f} M",
                         f"{d['largest'] / 1e6:.1f} M", f"{report['total_s']:.1f}",
                         f"{seconds:.1f}"])
    print(machine())
    print(table(["domain", "grid cells", "build", "work cells (sum over transforms)",
                 "largest array", "build s (build.json)", "process s"], rows))


if __name__ == "__main__":
    main()
