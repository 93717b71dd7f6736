"""Fault injection on the real command line (issue 12): builds SIGKILLed at moments spread over
the whole run and at every step of the commit, commits made to fail half-way, builds and meshes
racing on one folder. After each fault the output folder must hold config A's complete output or
config B's (A and B differ in grid size and field names, so a mix shows), and ``mesh`` must
reuse only a complete build.

The reference for "complete" is independent of the code under test: the bytes of every file of a
clean build and mesh of each config (builds are deterministic except for the timings in
``build.json`` and ``mesh.json``), the GeoTIFF shape read with rasterio, and the user's own files.

Every run is a real process executing ``rasterfield.cli.main(argv)``, exactly what
``python -m rasterfield.cli ...`` runs, forked from a server process that imported the package
once: a fresh interpreter spends about 1 s importing numpy, gmsh, rasterio and matplotlib, which
would make the 60-odd runs here take minutes. A few checks also run ``python -m rasterfield.cli``
itself. Faults inside the commit are placed by counting the filesystem calls the child makes while
``transaction._commit`` runs (the child then stops or raises at call k), so every step of the
commit is reached, not only the moments a timer happens to hit.
"""

from __future__ import annotations

import errno
import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
import rasterio
import shapely

import rasterfield
from rasterfield import layout, meshing
from rasterfield.config import load_config
from rasterfield.transaction import verify

from conftest import CRS, write_coast, write_config

SRC = Path(rasterfield.__file__).parent.parent
USER = {"notes.txt": b"the user's notes", "user/keep.txt": b"not rasterfield's"}
FIGURES = {"kill points tried": 0, "failed commits tried": 0, "races": 0, "mixed states found": 0}

SERVER = textwrap.dedent("""
    import errno, io, json, logging, os, sys, time, traceback
    from rasterfield import cli, transaction as txn
    import rasterfield.pipeline, rasterfield.meshing, rasterfield.plot  # noqa: F401
    import gmsh, pyogrio, rasterio, shapely, skimage.measure  # noqa: F401

    # warm up with a whole build and a sea geometry, so each forked run starts where a long-lived
    # interpreter would be; gmsh is not run here (its OpenMP threads would not survive a fork;
    # numba's are run on its workqueue layer, which does)
    import contextlib, shutil, tempfile
    from rasterfield.config import load_config
    from rasterfield.geometry import sea_geometry
    from rasterfield.inputs import prepare
    from rasterfield.io.geotiff import read_geotiff
    warm = tempfile.mkdtemp()
    with contextlib.redirect_stdout(io.StringIO()):
        cli.main(["-q", "build", sys.argv[1], "--out", warm + "/out"])
    config = load_config(sys.argv[1])
    size, grid = read_geotiff(warm + "/out/size.tif")
    sea_geometry(prepare(config).coastlines, size, grid, config.mesh.bounds,
                 config.mesh.min_island_area, config.mesh.coarsen)
    shutil.rmtree(warm)
    logging.getLogger().handlers.clear()  # each run's cli.main configures its own

    def hook_commit(h):
        events = []
        state = {"on": False}

        def event(name):
            if not state["on"]:
                return
            events.append(name)
            if len(events) == h["at"]:
                if h["mode"] == "pause":
                    with open(h["marker"], "w") as f:
                        f.write(name)
                    time.sleep(60)
                elif h["mode"] == "fail":
                    raise OSError(h.get("errno", errno.EIO), f"injected fault at {name}")

        def hooked(name, f):
            def call(*a, **k):
                event(name)
                return f(*a, **k)
            return call

        for name in ("link", "rename", "unlink", "rmdir", "mkdir", "chmod"):
            setattr(os, name, hooked(name, getattr(os, name)))
        txn._exchange = hooked("exchange", (lambda a, b: False) if h.get("fallback")
                               else txn._exchange)
        commit = txn._commit

        def counted(*a, **k):
            state["on"] = True
            try:
                return commit(*a, **k)
            finally:
                state["on"] = False
        txn._commit = counted
        return events

    def child(cmd):
        os.chdir(cmd["cwd"])
        os.dup2(os.open(os.devnull, os.O_RDONLY), 0)
        log = os.open(cmd["log"], os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        os.dup2(log, 1)
        os.dup2(log, 2)
        if "timeout" in cmd:  # a short lock wait, so a busy folder fails in a test's time
            for f in (txn.writing, txn.reading):
                f.__wrapped__.__defaults__ = f.__wrapped__.__defaults__[:-1] + (cmd["timeout"],)
        events = hook_commit(cmd["hook"]) if "hook" in cmd else None
        try:
            rc = cli.main(cmd["argv"])
        except SystemExit as exc:
            rc = exc.code if isinstance(exc.code, int) else 1
        except BaseException:
            traceback.print_exc()
            rc = 1
        if events is not None and cmd["hook"]["mode"] == "count":
            with open(cmd["hook"]["marker"], "w") as f:
                json.dump(events, f)
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(rc)

    print("READY", flush=True)
    for line in sys.stdin:
        cmd = json.loads(line)
        if cmd["op"] == "run":
            pid = os.fork()
            if pid == 0:
                child(cmd)
            print(pid, flush=True)
        else:
            print(os.waitstatus_to_exitcode(os.waitpid(cmd["pid"], 0)[1]), flush=True)
""")


class Server:
    """Forks CLI runs from one warm interpreter; the test kills them by pid."""

    def __init__(self, folder: Path, warm_config: Path):
        script = folder / "server.py"
        script.write_text(SERVER)
        env = {**os.environ, "PYTHONPATH": str(SRC), "NUMBA_THREADING_LAYER": "workqueue"}
        self.proc = subprocess.Popen([sys.executable, str(script), str(warm_config)],
                                     stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, text=True, env=env)
        assert self.proc.stdout.readline().strip() == "READY"
        self.folder = folder
        self.runs = 0

    def _ask(self, cmd) -> int:
        self.proc.stdin.write(json.dumps(cmd) + "\n")
        self.proc.stdin.flush()
        return int(self.proc.stdout.readline())

    def start(self, *argv, **opts):
        """Start ``rasterfield argv``; returns (pid, log path)."""
        self.runs += 1
        log = self.folder / f"run{self.runs}.log"
        pid = self._ask({"op": "run", "argv": ["-q", *map(str, argv)], "cwd": str(self.folder),
                         "log": str(log), **opts})
        return pid, log

    def wait(self, pid) -> int:
        return self._ask({"op": "wait", "pid": pid})

    def run(self, *argv, **opts):
        """Run to the end; returns (exit code, output)."""
        pid, log = self.start(*argv, **opts)
        return self.wait(pid), log.read_text()

    def close(self):
        self.proc.stdin.close()
        self.proc.wait()


class Ref:
    """A clean build and mesh of one config: the reference a folder is compared with."""

    def __init__(self, name, cfg_path, folder):
        self.name, self.cfg = name, cfg_path
        self.config = config = load_config(cfg_path)
        self.fingerprint = config.fingerprint()
        self.build_files = set(layout.build_files(config)) - {layout.BUILD_JSON}
        self.bytes = {rel: (folder / rel).read_bytes() for rel in self.build_files}
        self.grid = json.loads((folder / layout.BUILD_JSON).read_text())["grid"]
        self.msh = (folder / layout.MESH_MSH).read_bytes()
        self.triangles = json.loads((folder / layout.MESH_JSON).read_text())["triangles"]


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    """Three islands; A: 200 x 200 cells, fields coast + group; B: 160 x 160, coast + isles."""
    root = tmp_path_factory.mktemp("faults")
    write_coast(root / "isles.gpkg", [shapely.Point(6000, 6000).buffer(1500, 64),
                                      shapely.Point(13000, 8000).buffer(1200, 64),
                                      shapely.Point(9000, 14000).buffer(1800, 64)],
                ["a", "b", "c"])
    coast = {"name": "coast", "criterion": "proximity", "f_min": 0.0, "f_max": 6000.0,
             "size_min": 300.0, "size_max": 1500.0}
    for name, res, group in (("A", 100.0, "group"), ("B", 125.0, "isles")):
        write_config(root / f"{name}.toml",
                     {"crs": CRS, "bounds": [0.0, 0.0, 20000.0, 20000.0], "resolution": res},
                     {"path": "isles.gpkg", "id": "name"}, {"all": {"ids": ["a", "b", "c"]}},
                     [coast, {"name": group, "criterion": "group", "set": "all", "n": 4,
                              "f_min": 0.0, "f_max": 1500.0, "size_min": 300.0,
                              "size_max": 1500.0}])
    server = Server(root, root / "A.toml")
    refs, durations = {}, {}
    for name in "AB":
        t0 = time.monotonic()
        rc, text = server.run("build", f"{name}.toml", "--out", f"ref{name}")
        durations[name] = time.monotonic() - t0
        assert rc == 0, text
        rc, text = server.run("mesh", f"{name}.toml", "--out", f"ref{name}")
        assert rc == 0 and "size grid reused" in text, text
        refs[name] = Ref(name, root / f"{name}.toml", root / f"ref{name}")
    assert refs["A"].grid["shape"] == [200, 200] and refs["B"].grid["shape"] == [160, 160]
    yield root, server, refs, durations
    server.close()
    print("\nfault injection (issue 12): " + ", ".join(f"{k} {v}" for k, v in FIGURES.items()))


def tree(folder: Path) -> dict | None:
    if not folder.is_dir():
        return None
    return {p.relative_to(folder).as_posix(): p.read_bytes()
            for p in folder.rglob("*") if p.is_file()}


def siblings(out: Path) -> list[str]:
    """Staging and old trees beside OUT (the lock file is not one)."""
    return sorted(p.name for p in out.parent.iterdir()
                  if p.name.startswith(f".{out.name}.") and not p.name.endswith(".lock"))


def state_of(out: Path, refs) -> tuple[str | None, list[str]]:
    """Which complete output OUT holds ("A", "B", or None for no folder) and what is wrong with
    it (empty when it is exactly that build, its mesh files if any, and the user's files)."""
    files = tree(out)
    if files is None:
        return None, []
    bad = [f"user file {rel} changed or lost" for rel, data in USER.items()
           if files.get(rel) != data]
    try:
        build = json.loads(files[layout.BUILD_JSON])
    except (KeyError, ValueError) as exc:
        return "?", bad + [f"build.json unreadable ({exc!r})"]
    ref = next((r for r in refs.values() if r.fingerprint == build.get("fingerprint")), None)
    if ref is None:
        return "?", bad + ["build.json is of neither config"]
    manifest = build.get("manifest", {})
    bad += [f"{rel} does not match the manifest" for rel in verify(out, manifest)]
    if set(manifest) != ref.build_files:
        bad.append(f"manifest lists {sorted(manifest)}")
    if build["grid"] != ref.grid:
        bad.append(f"build.json grid {build['grid']}")
    if layout.SIZE_TIF in files:
        with rasterio.open(out / layout.SIZE_TIF) as ds:
            if [ds.height, ds.width] != ref.grid["shape"]:
                bad.append(f"size.tif is {ds.height} x {ds.width}, build.json says "
                           f"{ref.grid['shape']}")
    bad += [f"{rel} is not {ref.name}'s" for rel, data in ref.bytes.items()
            if files.get(rel) != data]
    mesh = [rel for rel in layout.MESH_FILES if rel in files]
    if mesh:
        report = json.loads(files[layout.MESH_JSON]) if layout.MESH_JSON in files else {}
        if len(mesh) != len(layout.MESH_FILES) or report.get("fingerprint") != ref.fingerprint \
                or report.get("size_grid") != ref.grid or files[layout.MESH_MSH] != ref.msh:
            bad.append(f"mesh files {mesh} are not a complete mesh of {ref.name}")
    other = set(files) - ref.build_files - set(USER) - set(layout.MESH_FILES) \
        - {layout.BUILD_JSON}
    bad += [f"{rel} belongs to no build of {ref.name}" for rel in sorted(other)]
    return ref.name, bad


def fresh_out(root: Path, refs, name: str, label: str) -> Path:
    """An output folder holding the complete reference output of ``name`` and the user's files
    (the reference is copied with its times; the commit moves files, so both are equal)."""
    out = root / label
    shutil.copytree(root / f"ref{name}", out, copy_function=shutil.copy2)
    for rel, data in USER.items():
        (out / rel).parent.mkdir(parents=True, exist_ok=True)
        (out / rel).write_bytes(data)
    assert state_of(out, refs) == (name, [])
    return out


def other(name: str) -> str:
    return "B" if name == "A" else "A"


def check(out, refs, where, allowed=("A", "B")) -> str:
    """Assert OUT is one complete output; count a mix. Returns the config it holds."""
    name, bad = state_of(out, refs)
    if name not in allowed or bad:
        FIGURES["mixed states found"] += 1
        pytest.fail(f"{where}: OUT holds {name} with {bad}; beside it {siblings(out)}")
    return name


def mesh_reuses(server, out, refs, name, where):
    """``rasterfield mesh`` of the config OUT holds: reuses the build, meshes B's grid for B."""
    rc, text = server.run("mesh", f"{name}.toml", "--out", out.name)
    assert rc == 0, f"{where}: {text}"
    report = json.loads((out / layout.MESH_JSON).read_text())
    assert report["build_reused"] and report["size_grid"] == refs[name].grid, where
    assert report["triangles"] == refs[name].triangles, where
    assert siblings(out) == [], f"{where}: mesh left {siblings(out)}"
    assert check(out, refs, f"{where}, after mesh") == name


def kill(server, pid):
    os.kill(pid, signal.SIGKILL)
    return server.wait(pid)


def finished(pid) -> bool:
    """Whether a run has exited (a zombie until the server reaps it)."""
    with open(f"/proc/{pid}/stat") as f:
        return f.read().rsplit(")", 1)[1].split()[0] == "Z"


def paused(path: Path, pid, seconds=30.0) -> bool:
    """Wait until run ``pid`` stops at its fault point (True) or exits without reaching it."""
    deadline = time.monotonic() + seconds
    while not path.exists():
        if finished(pid):
            return path.exists()
        assert time.monotonic() < deadline, f"run {pid} neither stopped nor exited"
        time.sleep(0.005)
    return True


def after_kill(server, out, refs, old, new, pid, where, mesh=False) -> str:
    """The checks after a build of ``new`` over ``old`` was killed; returns what OUT holds.

    ``meshing.reusable`` (what ``mesh`` decides by) runs after every kill; a real ``mesh`` run
    where asked, and always where it has to repair the folder."""
    FIGURES["kill points tried"] += 1
    left = siblings(out)
    # a killed run may leave its own staging (and old tree), never an earlier run's
    assert all(s.endswith(f"-{pid}") for s in left), f"{where}: {left}"
    if not out.exists():
        # only the rename-aside commit has this moment, between its two renames: the next run
        # puts the old tree back
        assert left == [f".{out.name}.old-{pid}", f".{out.name}.staging-{pid}"], where
        mesh_reuses(server, out, refs, old, where)
        return old
    now = check(out, refs, where, (old, new))
    for ref in refs.values():
        assert meshing.reusable(out, ref.config)[0] == (ref.name == now), f"{where}: {ref.name}"
    if mesh:
        mesh_reuses(server, out, refs, now, where)
    return now


def test_sigkill_at_moments_spread_over_the_build_leaves_a_or_b_complete(scene):
    root, server, refs, durations = scene
    out = fresh_out(root, refs, "A", "timed")
    span = 1.1 * max(durations.values())
    kills, name, flips = 10, "A", 0
    for k in range(kills):
        delay = span * (k + 0.5) / kills
        target = other(name)
        pid, _ = server.start("build", f"{target}.toml", "--out", out.name)
        time.sleep(delay)
        rc = kill(server, pid)
        now = after_kill(server, out, refs, name, target, pid,
                         f"build {target} killed at {delay:.2f} s (exit {rc})", k % 4 == 3)
        flips += now != name
        name = now
    mesh_reuses(server, out, refs, name, "after the timed kills")
    # the kills reached both sides of the commit point
    assert 0 < flips < kills, f"{flips} of {kills} kills came after the commit"


@pytest.mark.parametrize("fallback", [False, True], ids=["exchange", "rename-aside"])
def test_sigkill_at_every_step_of_the_commit_leaves_a_or_b_complete(scene, fallback):
    root, server, refs, _ = scene
    label = "commit-" + ("fallback" if fallback else "exchange")
    out = fresh_out(root, refs, "A", label)
    marker = root / f"{label}.events"
    rc, text = server.run("build", "B.toml", "--out", out.name,
                          hook={"mode": "count", "at": 0, "fallback": fallback,
                                "marker": str(marker)})
    assert rc == 0 and check(out, refs, "counting run") == "B", text
    events = json.loads(marker.read_text())
    switch = events.index("rename" if fallback else "exchange") + 1
    # every step up to the one after the switch, then two in the removal of the old tree
    points = [*range(1, switch + 3), switch + 5, len(events) - 2]
    name, flips = "B", 0
    for k in points:
        target = other(name)
        marker.unlink(missing_ok=True)
        pid, _ = server.start("build", f"{target}.toml", "--out", out.name,
                              hook={"mode": "pause", "at": k, "fallback": fallback,
                                    "marker": str(marker)})
        if not paused(marker, pid):
            # the old tree had fewer files than the counting run's: no step k to stop at
            assert server.wait(pid) == 0
            name = check(out, refs, f"build {target} ran through commit step {k}")
            continue
        where = f"build {target} killed at commit step {k} of {len(events)} ({marker.read_text()})"
        kill(server, pid)
        now = after_kill(server, out, refs, name, target, pid, where, k % 4 == 0)
        flips += now != name
        name = now
    mesh_reuses(server, out, refs, name, "after the commit kills")
    assert 0 < flips < len(points), f"{flips} of {len(points)} kills came after the switch"
