"""Progress: plain lines off a terminal, a bar on one, nothing when quiet; gmsh's messages."""

import io

import pytest

from rasterfield import progress as pg


class _Terminal(io.StringIO):
    def isatty(self):
        return True


@pytest.fixture(autouse=True)
def _loud():
    pg.set_quiet(False)
    yield
    pg.set_quiet(False)


def test_off_a_terminal_progress_writes_plain_lines_and_a_last_line():
    out = io.StringIO()
    with pg.progress(4, "distance transform", unit="rows", stream=out, interval=0) as bar:
        for _ in range(4):
            bar.update(1)
    lines = out.getvalue().splitlines()
    assert lines[0].startswith("distance transform: 25% (1/4 rows) after 0 s")
    assert lines[3].startswith("distance transform: 100% (4/4 rows)")
    assert lines[-1] == "distance transform: done, 4 rows in 0 s"
    assert "\r" not in out.getvalue() and "\x1b" not in out.getvalue()


def test_off_a_terminal_lines_wait_for_the_interval():
    out = io.StringIO()
    with pg.progress(1000, "write size.pos", stream=out, interval=3600) as bar:
        bar.update(500)
    assert out.getvalue() == ""  # short work: not a line, not even the last one


def test_on_a_terminal_progress_draws_one_bar_line():
    out = _Terminal()
    with pg.progress(10, "gmsh 1D", unit="curves", stream=out, delay=0) as bar:
        bar.update(10)
    text = out.getvalue()
    assert text.startswith("\rgmsh 1D: [") and text.endswith("\n")
    assert text.count("\n") == 1
    assert "100% 10/10 curves" in text


def test_on_a_terminal_short_work_leaves_no_bar():
    out = _Terminal()
    with pg.progress(10, "write size.tif", stream=out, delay=3600) as bar:
        bar.update(10)
    assert out.getvalue() == ""


def test_quiet_writes_nothing():
    pg.set_quiet(True)
    for out in (io.StringIO(), _Terminal()):
        with pg.progress(3, "group criterion", stream=out, interval=0, delay=0) as bar:
            bar.update(3)
        assert out.getvalue() == ""


def test_unknown_total_counts_without_a_percentage():
    out = io.StringIO()
    with pg.progress(None, "read coastlines", unit="features", stream=out, interval=0) as bar:
        bar.update(7)
    assert out.getvalue().splitlines()[0].startswith("read coastlines: (7 features) after")


# Lines as gmsh 4.15 prints them with General.Terminal = 1, and as gmsh.logger.get() returns them.
TERMINAL = ["Info    : Meshing 1D...",
            "Info    : [  0%] Meshing curve 1 (Ellipse)",
            "Info    : [ 10%] Meshing curve 2 (Ellipse)",
            "Info    : [100%] Meshing curve 12 (Ellipse)",
            "Info    : Done meshing 1D (Wall 0.000979275s, CPU 0.000836s)",
            "Info    : Meshing 2D...",
            "Info    : [ 60%] Meshing surface 8 (Plane, Frontal-Delaunay)",
            "Info    : Done meshing 2D (Wall 0.264051s, CPU 0.171536s)",
            "Info    : 4948 nodes 9884 elements"]


def test_gmsh_fraction_reads_stages_and_percentages():
    assert [pg.gmsh_fraction(m) for m in TERMINAL] == [0.0, 0.0, 0.1, 1.0, 1.0, 0.0, 0.6, 1.0,
                                                       None]
    assert pg.gmsh_fraction("Info: Meshing 1D...") == 0.0
    assert pg.gmsh_fraction("Info: Meshing curve 3 (Line)") is None
    assert pg.gmsh_fraction("Progress: Meshing 1D...") is None
    assert pg.gmsh_fraction("Warning : [ 10%] something") is None


def test_gmsh_progress_counts_the_loggers_entities_of_a_real_gmsh_run():
    gmsh = pytest.importorskip("gmsh")
    gmsh.initialize(["-v", "0"], readConfigFiles=False)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.model.add("disks")
        for k in range(4):
            gmsh.model.occ.addDisk(3.0 * k, 0, 0, 1, 1)
        gmsh.model.occ.synchronize()
        gmsh.option.setNumber("Mesh.MeshSizeMax", 0.5)
        gmsh.logger.start()
        gmsh.model.mesh.generate(2)
        messages = gmsh.logger.get()
        gmsh.logger.stop()
    finally:
        gmsh.finalize()
    out = io.StringIO()
    adapter = pg.GmshProgress({"1D": 4, "2D": 4}, stream=out)
    fractions = [f for f in map(adapter.feed, messages) if f is not None]
    adapter.close()
    # per stage: 0 at the start, 0, 1/4, 2/4, 3/4 as curves 1-4 start, 1 when done
    assert fractions == [0.0, 0.0, 0.25, 0.5, 0.75, 1.0] * 2
