"""Grid construction limits and the memory check (MemAvailable and RLIMIT_AS)."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import pytest

from rasterfield.grid import MAX_CELLS_PER_SIDE, Grid, GridError, check_memory

UTM = "EPSG:32634"


@pytest.mark.parametrize("bounds, resolution, axis", [
    ((0, 0, 1000, 1000), 1e-300, "x"),
    ((-1e308, 0, 1e308, 1000), 1.0, "x"),
    ((0, -1e308, 1000, 1e308), 1e300, "y"),
    ((0, 0, 1000, 2**31 * 1.0), 1.0, "y"),
])
def test_bounds_and_resolution_giving_too_many_cells_are_a_grid_error(bounds, resolution, axis):
    with pytest.raises(GridError, match=rf"cells along {axis} \(at most 2,147,483,647\)"):
        Grid.from_bounds(bounds, resolution, UTM)


def test_largest_allowed_side_is_accepted():
    g = Grid.from_bounds((0, 0, MAX_CELLS_PER_SIDE - 1, 1), 1.0, UTM)
    assert g.shape == (1, MAX_CELLS_PER_SIDE - 1)


def test_memory_check_refuses_what_exceeds_the_given_memory():
    with pytest.raises(GridError, match=r"only 1\.0 GiB is available"):
        check_memory(2**30, 2.0, "test", available=2**30)
    assert check_memory(2**20, 2.0, "test", available=2**30) == 2**21


def test_memory_check_honours_the_address_space_limit_before_allocating():
    # in a child: RLIMIT_AS applies to the whole process and cannot be raised again
    code = textwrap.dedent("""
        import resource, sys
        from rasterfield.grid import GridError, check_memory
        with open("/proc/self/status") as f:
            vm = next(int(l.split()[1]) * 1024 for l in f if l.startswith("VmSize:"))
        limit = vm + 512 * 2**20
        resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
        check_memory(100 * 2**20, 1.0, "small")           # 100 MiB fit under the limit
        try:
            check_memory(2**30, 1.0, "build")             # 1 GiB does not
        except GridError as exc:
            print(exc)
            sys.exit(0)
        sys.exit(1)
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=False)
    assert out.returncode == 0, out.stderr
    assert "build: 1,073,741,824 cells need about 1.0 GiB" in out.stdout
    assert "is left under the address-space limit (ulimit -v" in out.stdout
