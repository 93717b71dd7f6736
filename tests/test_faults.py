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
once and ran one build (with numba on its fork-safe workqueue threading layer): a fresh
interpreter spends 1-2 s importing numpy, gmsh, rasterio and matplotlib and loading numba's cache,
which would make the ~100 runs here take minutes. Two checks run ``python -m rasterfield.cli``
itself. Faults inside the commit are placed by counting the filesystem calls the child makes while
``transaction._commit`` runs (the child then stops or raises at call k), so every step of the
commit is reached, not only the moments a timer happens to hit.
"""

from __future__ import annotations

import errno
import json
import os
import re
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
from rasterfield.transaction import verify, writing

from conftest import CRS, write_coast, write_config

SRC = Path(rasterfield.__file__).parent.parent
USER = {"notes.txt": b"the user's notes", "user/keep.txt": b"not rasterfield's"}
EVENTS = {}  # commit steps of a build of B over A, by fallback, as counted by the commit kills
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

        def event(name, a):
            # pathlib's mkdir(exist_ok=True) tries os.mkdir on existing folders and ignores
            # any error then: not a step that can fail
            if not state["on"] or (name == "mkdir" and os.path.isdir(a[0])):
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
                event(name, a)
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
        self.live = set()  # started and not yet waited for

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
        self.live.add(pid)
        return pid, log

    def wait(self, pid) -> int:
        self.live.discard(pid)
        return self._ask({"op": "wait", "pid": pid})

    def run(self, *argv, **opts):
        """Run to the end; returns (exit code, output)."""
        pid, log = self.start(*argv, **opts)
        return self.wait(pid), log.read_text()

    def close(self):
        """Stop the server, killing runs a failed test left paused (they hold a lock)."""
        for pid in sorted(self.live):
            os.kill(pid, signal.SIGKILL)
            self.wait(pid)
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
        self.mesh_bytes = {rel: (folder / rel).read_bytes()
                           for rel in (layout.MESH_MSH, layout.MESH_PNG)}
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
        t0 = time.monotonic()
        rc, text = server.run("mesh", f"{name}.toml", "--out", f"ref{name}")
        durations[f"mesh {name}"] = time.monotonic() - t0
        assert rc == 0 and "size grid reused" in text, text
        refs[name] = Ref(name, root / f"{name}.toml", root / f"ref{name}")
    assert refs["A"].grid["shape"] == [200, 200] and refs["B"].grid["shape"] == [160, 160]
    yield root, server, refs, durations
    server.close()
    print(f"\nfault injection (issue 12), {server.runs} command-line runs: "
          + ", ".join(f"{k} {v}" for k, v in FIGURES.items()))

# what `mesh` writes without --export
MESH_WRITTEN = (layout.MESH_MSH, layout.MESH_JSON, layout.MESH_PNG)


def tree(folder: Path) -> dict | None:
    if not folder.is_dir():
        return None
    return {p.relative_to(folder).as_posix(): p.read_bytes()
            for p in folder.rglob("*") if p.is_file()}


def siblings(out: Path) -> list[str]:
    """Staging and old trees beside OUT (the lock file is not one)."""
    return sorted(p.name for p in out.parent.iterdir()
                  if p.name.startswith(f".{out.name}.") and not p.name.endswith(".lock"))


def state_of(out: Path, refs, user=True) -> tuple[str | None, list[str]]:
    """Which complete output OUT holds ("A", "B", or None for no folder) and what is wrong with
    it (empty when it is exactly that build, its mesh files if any, and the user's files)."""
    files = tree(out)
    if files is None:
        return None, []
    bad = [f"user file {rel} changed or lost" for rel, data in USER.items()
           if user and files.get(rel) != data]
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
    mesh = [rel for rel in MESH_WRITTEN if rel in files]
    if mesh:
        report = json.loads(files[layout.MESH_JSON]) if layout.MESH_JSON in files else {}
        if len(mesh) != len(MESH_WRITTEN) or report.get("fingerprint") != ref.fingerprint \
                or report.get("size_grid") != ref.grid \
                or any(files.get(rel) != data for rel, data in ref.mesh_bytes.items()):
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


def check(out, refs, where, allowed=("A", "B"), user=True) -> str:
    """Assert OUT is one complete output; count a mix. Returns the config it holds."""
    name, bad = state_of(out, refs, user)
    if name not in allowed or bad:
        FIGURES["mixed states found"] += 1
        pytest.fail(f"{where}: OUT holds {name} with {bad}; beside it {siblings(out)}")
    return name


def mesh_reuses(server, out, refs, name, where):
    """``rasterfield mesh`` of the config OUT holds reuses its build and meshes its grid."""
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


def poll(condition, pid, seconds=30.0) -> bool:
    """Wait until ``condition()`` holds or run ``pid`` has exited; True where it exited first."""
    deadline = time.monotonic() + seconds
    while not condition():
        if finished(pid):
            return True
        assert time.monotonic() < deadline, f"run {pid} neither got there nor exited"
        time.sleep(0.001)
    return False


def staged(out: Path, pid) -> int | None:
    """Files in the staging folder of run ``pid`` (None where it has none)."""
    stage = out.parent / f".{out.name}.staging-{pid}"
    try:
        return sum(1 for p in stage.rglob("*") if p.is_file()) if stage.is_dir() else None
    except FileNotFoundError:  # committed while counting
        return None


def holds(out: Path, ref) -> bool:
    """Whether OUT's build.json is ``ref``'s (read while a run may be committing)."""
    try:
        return json.loads((out / layout.BUILD_JSON).read_text()).get("fingerprint") \
            == ref.fingerprint
    except (FileNotFoundError, ValueError):
        return False


def test_sigkill_at_moments_spread_over_the_build_leaves_a_or_b_complete(scene):
    """Kills at two moments before the transaction starts, then as the staging folder fills
    (the test watches it and kills when it holds n files, n = 0 .. all of them and build.json),
    then once the new output is in place: every stage of the run, by what it has written."""
    root, server, refs, _ = scene
    out = fresh_out(root, refs, "A", "timed")
    moments = [("delay", 0.01), ("delay", 0.05)]
    moments += [("staged", n) for n in range(len(refs["B"].build_files) + 2)]
    moments += [("committed", None)]
    name, landed = "A", []
    for what, arg in moments:
        target = other(name)
        pid, _ = server.start("build", f"{target}.toml", "--out", out.name)
        if what == "delay":
            time.sleep(arg)
        elif what == "staged":
            poll(lambda pid=pid, arg=arg: (n := staged(out, pid)) is not None and n >= arg, pid)
        else:
            poll(lambda ref=refs[target]: holds(out, ref), pid)
        files = staged(out, pid)
        rc = kill(server, pid)
        now = after_kill(server, out, refs, name, target, pid,
                         f"build {target} killed {what} {arg} (exit {rc})", what == "committed")
        landed.append((what, arg, files, now != name))
        name = now
    mesh_reuses(server, out, refs, name, "after the timed kills")
    print(f"\nbuild kills (moment, files staged then, new output in): {landed}")
    assert not landed[0][3] and landed[-1][3], landed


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
    events = EVENTS[fallback] = json.loads(marker.read_text())
    switch = events.index("rename" if fallback else "exchange") + 1
    # every step up to the one after the switch, and one late in the removal of the old tree
    # (which has 15 steps or more whichever build it holds); the rename-aside commit shares its
    # first steps (keeping the user's files) with the exchange, so only its own are tried
    points = [*range(switch - 1 if fallback else 1, switch + 3), switch + 12]
    name, flips = "B", 0
    for k in points:
        target = other(name)
        marker.unlink(missing_ok=True)
        pid, _ = server.start("build", f"{target}.toml", "--out", out.name,
                              hook={"mode": "pause", "at": k, "fallback": fallback,
                                    "marker": str(marker)})
        if poll(marker.exists, pid) and not marker.exists():
            # the old tree had fewer files than the counting run's: no step k to stop at
            assert server.wait(pid) == 0
            name = check(out, refs, f"build {target} ran through commit step {k}")
            continue
        where = f"build {target} killed at commit step {k} of {len(events)} ({marker.read_text()})"
        kill(server, pid)
        now = after_kill(server, out, refs, name, target, pid, where)
        flips += now != name
        name = now
    mesh_reuses(server, out, refs, name, "after the commit kills")
    assert 0 < flips < len(points), f"{flips} of {len(points)} kills came after the switch"


def test_sigkill_of_mesh_runs_leaves_the_build_with_a_complete_mesh_or_none(scene):
    """``mesh`` commits the same way: killed while reusing A's build, or while building B first
    over A, the folder holds A (with no mesh files, or A's complete mesh) or B with B's mesh."""
    root, server, refs, durations = scene
    out = fresh_out(root, refs, "A", "meshkill")
    # a mesh that builds first takes about a build and a mesh
    span = 1.1 * (durations["B"] + durations["mesh B"])
    for rel in MESH_WRITTEN:
        (out / rel).unlink()
    name, kills, meshed = "A", 4, 0
    for k in range(kills):
        target = "A" if k % 2 else "B"
        pid, _ = server.start("mesh", f"{target}.toml", "--out", out.name)
        delay = span * (k + 0.5) / kills
        time.sleep(delay)
        rc = kill(server, pid)
        where = f"mesh {target} killed at {delay:.2f} s (exit {rc})"
        name = after_kill(server, out, refs, name, target, pid, where)
        meshed += (out / layout.MESH_JSON).exists()
    print(f"\n{meshed} of {kills} killed mesh runs had committed")
    mesh_reuses(server, out, refs, name, "after the mesh kills")


@pytest.mark.parametrize("fallback", [False, True], ids=["exchange", "rename-aside"])
def test_commit_failing_at_each_step_leaves_a_or_b_complete_and_no_staging(scene, fallback):
    root, server, refs, _ = scene
    label = "fail-" + ("fallback" if fallback else "exchange")
    out = fresh_out(root, refs, "A", label)
    name = "A"
    if fallback not in EVENTS:
        marker = root / f"{label}.events"
        rc, text = server.run("build", "B.toml", "--out", out.name,
                              hook={"mode": "count", "at": 0, "fallback": fallback,
                                    "marker": str(marker)})
        assert rc == 0 and check(out, refs, "counting run") == "B", text
        EVENTS[fallback], name = json.loads(marker.read_text()), "B"
    events = EVENTS[fallback]
    # the steps before the switch keep the user's files, the switch is one exchange or the
    # second of two renames; the removal of the old tree after it can fail with warnings only.
    # The rename-aside commit shares its first steps with the exchange: only its own are tried.
    switch = len(events) - events[::-1].index("rename" if fallback else "exchange")
    first = switch - 2 if fallback else 1
    for k in [*range(first, switch + 1), switch + 3]:
        target = other(name)
        for code in (errno.EIO, errno.ENOSPC) if k == 1 else (errno.EIO,):
            pid, log = server.start("build", f"{target}.toml", "--out", out.name,
                                    hook={"mode": "fail", "at": k, "fallback": fallback,
                                          "errno": code})
            rc, text = server.wait(pid), log.read_text()
            FIGURES["failed commits tried"] += 1
            where = f"build {target} failing at commit step {k} (errno {code}): {text}"
            now = check(out, refs, where, (name, target))
            if k <= switch:
                expect = "no space left on device" if code == errno.ENOSPC else "injected fault"
                assert now == name and rc == 2 and expect in text, where
                assert siblings(out) == [], where
            else:
                # the new output is in; what is left of the old tree is named in a warning and
                # removed by the next run
                assert now == target and rc == 0 and "could not remove" in text, where
                assert siblings(out) in ([], [f".{out.name}.old-{pid}"]), where
            name = now
    mesh_reuses(server, out, refs, name, "after the failed commits")


def immutable(path: Path, on: bool):
    """Make a folder read-only even for root (chattr +i), or plain read-only for other users."""
    if os.geteuid() == 0:
        subprocess.run(["chattr", "+i" if on else "-i", str(path)], check=True)
    else:
        path.chmod(0o555 if on else 0o755)


def test_read_only_criteria_folder_leaves_a_or_b_complete(scene):
    root, server, refs, _ = scene
    if os.geteuid() == 0 and shutil.which("chattr") is None:
        pytest.skip("root without chattr: no folder is read-only")
    out = fresh_out(root, refs, "A", "readonly")
    folder = out / layout.CRITERIA_DIR
    immutable(folder, True)
    try:
        rc, text = server.run("build", "B.toml", "--out", out.name)
        FIGURES["failed commits tried"] += 1
        name = check(out, refs, f"build B over a read-only criteria/: {text}")
        # the folders are exchanged whole, so only the removal of the old tree can fail
        assert (rc, name) in ((0, "B"), (2, "A")), text
        held = siblings(out)
    finally:
        for p in [folder, *(out.parent / s / layout.CRITERIA_DIR for s in siblings(out))]:
            if p.is_dir():
                immutable(p, False)
    mesh_reuses(server, out, refs, name, "after the read-only criteria/")
    assert held == [] or "could not remove" in text, held


def test_criteria_replaced_by_a_file_then_restored_is_never_reused_as_b(scene):
    """The issue's reproduction: build A, replace criteria/ by a plain file, build B (refused or
    done cleanly), restore A's criteria/: ``mesh B`` must not reuse a folder that is not B."""
    root, server, refs, _ = scene
    out = fresh_out(root, refs, "A", "criteriafile")
    backup = root / "criteria-of-A"
    (out / layout.CRITERIA_DIR).rename(backup)
    (out / layout.CRITERIA_DIR).write_text("not a folder")
    rc, text = server.run("build", "B.toml", "--out", out.name)
    FIGURES["failed commits tried"] += 1
    assert siblings(out) == [], text
    if rc == 0:
        assert check(out, refs, f"build B over criteria as a file: {text}") == "B"
    else:
        assert rc == 2 and (out / layout.CRITERIA_DIR).read_text() == "not a folder", text
    folder = out / layout.CRITERIA_DIR
    if folder.is_dir():
        shutil.rmtree(folder)
    else:
        folder.unlink()
    backup.rename(folder)
    assert not meshing.reusable(out, refs["B"].config)[0]
    rc, text = server.run("mesh", "B.toml", "--out", out.name)
    report = json.loads((out / layout.MESH_JSON).read_text())
    assert rc == 0 and not report["build_reused"], text
    assert "manifest" in report["build_reason"] or "another config" in report["build_reason"]
    assert report["triangles"] == refs["B"].triangles and check(out, refs, "mesh B") == "B"


@pytest.mark.parametrize("intruder", ["build.json", "size.tif"])
def test_mesh_rebuilds_a_hand_made_mix_and_says_why(scene, intruder):
    """The mix the issue met (one build's build.json beside another's size files): mesh of
    either config rebuilds, naming the file that does not match."""
    root, server, refs, _ = scene
    out = fresh_out(root, refs, "A", f"mix-{intruder}")
    shutil.copy2(root / "refB" / intruder, out / intruder)
    name = "B" if intruder == "build.json" else "A"
    rc, text = server.run("mesh", f"{name}.toml", "--out", out.name)
    report = json.loads((out / layout.MESH_JSON).read_text())
    assert rc == 0 and not report["build_reused"], text
    assert "do not match its manifest" in report["build_reason"], report["build_reason"]
    if intruder == "size.tif":
        assert "size.tif" in report["build_reason"], report["build_reason"]
    assert report["triangles"] == refs[name].triangles and check(out, refs, "mesh") == name


def mesh_line(text):
    """(triangles, "reused" or "built") from the first line of ``rasterfield mesh``."""
    m = re.search(r"([\d,]+) triangles \(.*size grid (reused|built)\)", text)
    assert m, text
    return int(m.group(1).replace(",", "")), m.group(2)


@pytest.mark.parametrize("first, second", [
    (("build", "A"), ("mesh", "B")), (("build", "A"), ("build", "B"))])
def test_build_and_mesh_racing_on_one_folder_wait_for_each_other(scene, first, second):
    root, server, refs, _ = scene
    out = fresh_out(root, refs, "A", f"race-{first[0]}{first[1]}-{second[0]}{second[1]}")
    (out / layout.MESH_JSON).unlink()  # OUT holds A's build only
    (out / layout.MESH_MSH).unlink()
    (out / layout.MESH_PNG).unlink()
    runs = [server.start(cmd, f"{name}.toml", "--out", out.name) for cmd, name in (first, second)]
    FIGURES["races"] += 1
    texts = []
    for (pid, log), (cmd, name) in zip(runs, (first, second)):
        rc = server.wait(pid)
        texts.append(log.read_text())
        assert rc == 0, texts[-1]
        if cmd == "mesh":
            triangles, how = mesh_line(texts[-1])
            assert triangles == refs[name].triangles, texts[-1]
            # OUT held A only, and no racing run wrote a B build before this mesh could see it
            # unless that run was a build of B
            if how == "reused" and name == "B":
                assert ("build", "B") in (first, second), texts[-1]
    assert siblings(out) == []
    check(out, refs, f"{first} racing {second}: {texts}")


@pytest.mark.parametrize("first, second", [(("build", "B"), ("build", "A")),
                                           (("mesh", "B"), ("build", "A"))])
def test_racing_writer_with_a_short_wait_fails_naming_the_pid_and_leaves_one_output(
        scene, first, second):
    root, server, refs, _ = scene
    out = fresh_out(root, refs, "A", f"busy-{first[0]}-{second[0]}")
    runs = [server.start(cmd, f"{name}.toml", "--out", out.name, timeout=0.05)
            for cmd, name in (first, second)]
    FIGURES["races"] += 1
    done = [(pid, server.wait(pid), log.read_text()) for pid, log in runs]
    failed = [d for d in done if d[1] != 0]
    # the loser waited 0.05 s while the winner worked (0.3 s or more)
    assert len(failed) == 1, done
    winner = next(d for d in done if d[1] == 0)
    # the CLI does not map FolderBusy to exit 2 yet: exit 1 (traceback) is accepted for now
    assert failed[0][1] in (1, 2) and f"pid {winner[0]} is writing" in failed[0][2], failed
    assert siblings(out) == []
    won = first if winner is done[0] else second
    assert check(out, refs, f"{won} won: {done}") == won[1]


def test_failed_or_killed_build_into_a_new_folder_leaves_no_folder(scene):
    root, server, refs, _ = scene
    write_config(root / "far.toml",
                 {"crs": CRS, "bounds": [900000.0, 900000.0, 920000.0, 920000.0],
                  "resolution": 100.0}, {"path": "isles.gpkg", "id": "name"}, {},
                 [{"name": "coast", "criterion": "proximity", "f_min": 0.0, "f_max": 6000.0,
                   "size_min": 300.0, "size_max": 1500.0}])
    rc, text = server.run("build", "far.toml", "--out", "new/deeper/out")
    assert rc == 2 and "the grid and its halo" in text, text
    assert not (root / "new").exists()
    # a commit failing at its one step, the rename of the staging to OUT
    rc, text = server.run("build", "A.toml", "--out", "new/out",
                          hook={"mode": "fail", "at": 1, "errno": errno.EIO})
    FIGURES["failed commits tried"] += 1
    assert rc == 2 and "injected fault at rename" in text and not (root / "new").exists(), text
    # killed half-way: only its staging is left, and the next run removes it
    out = root / "new" / "out"
    pid, _ = server.start("build", "B.toml", "--out", "new/out")
    assert not poll(lambda: staged(out, pid) is not None, pid), "build B never staged"
    kill(server, pid)
    FIGURES["kill points tried"] += 1
    assert not out.exists() and siblings(out) == [f".out.staging-{pid}"]
    rc, text = server.run("mesh", "A.toml", "--out", "new/out")
    assert rc == 0 and siblings(out) == [] and mesh_line(text) == (refs["A"].triangles, "built")
    assert check(out, refs, "mesh A into the folder of a killed build", ("A",), False) == "A"


def test_empty_out_is_refused_by_the_real_command_line(tmp_path, scene):
    root = scene[0]
    shutil.copy2(root / "A.toml", tmp_path / "A.toml")
    shutil.copy2(root / "isles.gpkg", tmp_path / "isles.gpkg")
    before = sorted(os.listdir(tmp_path))
    proc = subprocess.run([sys.executable, "-m", "rasterfield.cli", "build", "A.toml",
                           "--out", ""], cwd=tmp_path, capture_output=True, text=True, check=False,
                          env={**os.environ, "PYTHONPATH": str(SRC)})
    assert proc.returncode == 2 and "--out" in proc.stderr, proc.stderr
    assert sorted(os.listdir(tmp_path)) == before
    assert [p for p in os.listdir(tmp_path.parent) if p.startswith(f".{tmp_path.name}.")] == []
    # the library refuses it too (realpath("") is the current folder)
    with pytest.raises(ValueError, match="empty path"):
        with writing("", owns=layout.is_build_output):
            pass


def test_sigkill_of_a_python_m_build_is_repaired_by_the_next_run(scene):
    """The same with a fresh interpreter: ``python -m rasterfield.cli build B`` killed while it
    stages, then ``mesh A`` reuses A and removes the staging."""
    root, server, refs, _ = scene
    out = fresh_out(root, refs, "A", "python-m")
    proc = subprocess.Popen([sys.executable, "-m", "rasterfield.cli", "-q", "build", "B.toml",
                             "--out", out.name], cwd=root, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, env={**os.environ, "PYTHONPATH": str(SRC)})
    deadline = time.monotonic() + 60
    while not any(s.startswith(f".{out.name}.staging") for s in siblings(out)):
        assert proc.poll() is None and time.monotonic() < deadline, "build B never staged"
        time.sleep(0.005)
    time.sleep(0.1)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    after_kill(server, out, refs, "A", "B", proc.pid, "python -m build B killed while staging",
               mesh=True)
