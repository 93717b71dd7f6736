"""gmsh's time per triangle against the size of the surface it meshes: why ``[mesh] strips =
"auto"`` cuts the sea into strips of about STRIP_EACH (10,000) expected triangles
(:mod:`rasterfield.geometry`), on one thread as much as on many.

A unit square cut into K vertical strips (one plane surface each, sharing their sides), a
smooth MathEval size h (1 + 2 x y), Frontal-Delaunay (and Delaunay) on ONE thread, 2D meshing
timed alone (the 1D mesh done first). Each case in its own process, the fastest of
``--repeat``.

    python benchmarks/bench_gmsh_surfaces.py [--repeat 2]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from common import machine, table  # noqa: E402

CASE = """
import sys, time
import gmsh
k, h, algorithm = int(sys.argv[1]), float(sys.argv[2]), int(sys.argv[3])
gmsh.initialize(readConfigFiles=False)
gmsh.option.setNumber("General.Terminal", 0)
geo = gmsh.model.geo
bottom = [geo.addPoint(i / k, 0, 0) for i in range(k + 1)]
top = [geo.addPoint(i / k, 1, 0) for i in range(k + 1)]
sides = [geo.addLine(bottom[i], top[i]) for i in range(k + 1)]
for i in range(k):
    south, north = geo.addLine(bottom[i], bottom[i + 1]), geo.addLine(top[i + 1], top[i])
    geo.addPlaneSurface([geo.addCurveLoop([south, sides[i + 1], north, -sides[i]])])
geo.synchronize()
f = gmsh.model.mesh.field
size = f.add("MathEval")
f.setString(size, "F", f"{h}*(1+2*x*y)")
f.setAsBackgroundMesh(size)
for name, value in (("Mesh.MeshSizeExtendFromBoundary", 0), ("Mesh.MeshSizeFromPoints", 0),
                    ("Mesh.MeshSizeFromCurvature", 0), ("General.NumThreads", 1),
                    ("Mesh.MaxNumThreads2D", 1), ("Mesh.Algorithm", algorithm)):
    gmsh.option.setNumber(name, value)
gmsh.model.mesh.generate(1)
t = time.perf_counter()
gmsh.model.mesh.generate(2)
seconds = time.perf_counter() - t
print(len(gmsh.model.mesh.getElementsByType(2)[0]), seconds)
"""

CASES = [(6, 0.004, k) for k in (1, 4, 16)] + [(6, 0.002, k) for k in (1, 4, 16, 64)] + [
    (5, 0.004, k) for k in (1, 16)]
ALGORITHM = {6: "frontal", 5: "delaunay"}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeat", type=int, default=2)
    args = parser.parse_args()
    print(machine())
    rows = []
    for algorithm, h, k in CASES:
        runs = [subprocess.run([sys.executable, "-c", CASE, str(k), str(h), str(algorithm)],
                               capture_output=True, text=True, check=True).stdout.split()
                for _ in range(args.repeat)]
        triangles = int(runs[0][0])
        seconds = min(float(r[1]) for r in runs)
        rows.append([ALGORITHM[algorithm], f"{h:g}", k, f"{triangles:,}",
                     f"{triangles // k:,}", f"{seconds:.2f}", f"{seconds / triangles * 1e6:.1f}"])
    print(f"2D meshing on one thread, fastest of {args.repeat}")
    print(table(["algorithm", "h", "surfaces", "triangles", "per surface", "2D s",
                 "us per triangle"], rows))


if __name__ == "__main__":
    main()
