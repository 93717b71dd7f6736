"""Output folders as transactions: real processes killed at every step of a commit, commits made
to fail half-way, writers and readers racing, manifests against hashlib.

The reference for "complete output" is the byte content of every file, read directly from the
folder and compared with the two versions the writer knows (not the module's own manifest).
"""

from __future__ import annotations

import errno
import hashlib
import os
import random
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path
from types import SimpleNamespace

import pytest

from rasterfield import transaction as txn
from rasterfield.transaction import FolderBusy, manifest, reading, verify, writing

SRC = Path(txn.__file__)

# two builds with different file sets and sizes, some in subfolders; B drops fields/b.tif,
# criteria/b.tif and mesh.msh and adds deep/x/y.bin
VERSIONS = {
    "A": {"build.json": 300, "size.tif": 200_000, "fields/a.tif": 50_000,
          "fields/b.tif": 70_000, "criteria/a.tif": 10_000, "criteria/b.tif": 1,
          "mesh.msh": 120_000},
    "B": {"build.json": 310, "size.tif": 330_000, "fields/a.tif": 40_000,
          "criteria/a.tif": 9_000, "deep/x/y.bin": 65_000},
}
FOREIGN = {"notes.txt": b"user notes", "user/keep.txt": b"not rasterfield's"}
OWNED_PREFIXES = ("fields/", "criteria/", "deep/")
OWNED_NAMES = {"build.json", "size.tif", "mesh.msh"}


def owns(rel: str) -> bool:
    return rel in OWNED_NAMES or rel.startswith(OWNED_PREFIXES)


def content(version: str, rel: str, n: int) -> bytes:
    seed = hashlib.sha256(f"{version}:{rel}".encode()).digest()
    return (seed * (n // len(seed) + 1))[:n]


def expected(version: str) -> dict:
    files = {rel: content(version, rel, n) for rel, n in VERSIONS[version].items()}
    files.update(FOREIGN)
    return files


def tree(folder: Path) -> dict | None:
    """Every file below ``folder`` -> its bytes; None when the folder does not exist."""
    if not folder.exists():
        return None
    return {p.relative_to(folder).as_posix(): p.read_bytes()
            for p in folder.rglob("*") if p.is_file()}


def stale(out: Path) -> list[str]:
    return sorted(p.name for p in out.parent.iterdir()
                  if p.name.startswith(f".{out.name}.") and not p.name.endswith(".lock"))


def stage_version(stage: Path, version: str):
    for rel, n in VERSIONS[version].items():
        (stage / rel).parent.mkdir(parents=True, exist_ok=True)
        (stage / rel).write_bytes(content(version, rel, n))


def commit_in_process(out: Path, version: str):
    with writing(out, owns) as stage:
        stage_version(stage, version)


@pytest.fixture
def out(tmp_path) -> Path:
    return make_out(tmp_path / "out")


def make_out(out: Path) -> Path:
    """OUT holding version A (committed) and the user's own files."""
    out.mkdir(parents=True)
    for rel, data in FOREIGN.items():
        (out / rel).parent.mkdir(parents=True, exist_ok=True)
        (out / rel).write_bytes(data)
    commit_in_process(out, "A")
    assert tree(out) == expected("A")
    return out


# the child loads transaction.py by path: the package's __init__ imports numpy, gmsh, rasterio,
# which would make each of the ~100 child processes take a second to start
CHILD = textwrap.dedent("""
    import importlib.util, os, sys, time, hashlib
    spec = importlib.util.spec_from_file_location("txn", {src!r})
    txn = importlib.util.module_from_spec(spec); spec.loader.exec_module(txn)
    out, mode, kill_at = sys.argv[1], sys.argv[2], int(sys.argv[3])
    versions = {versions!r}
    owned_prefixes, owned_names = {prefixes!r}, {names!r}
    owns = lambda rel: rel in owned_names or rel.startswith(owned_prefixes)
    events = 0

    def event(name):
        global events
        events += 1
        if events == kill_at:
            print("PAUSE", name, flush=True)
            time.sleep(60)

    def hooked(name, f):
        def call(*a, **k):
            event(name)
            return f(*a, **k)
        return call

    for name in ("link", "rename", "unlink", "rmdir", "mkdir"):
        setattr(os, name, hooked(name, getattr(os, name)))
    txn._exchange = hooked("exchange", txn._exchange if mode != "fallback"
                           else lambda a, b: False)

    def content(version, rel, n):
        seed = hashlib.sha256(f"{{version}}:{{rel}}".encode()).digest()
        return (seed * (n // len(seed) + 1))[:n]

    def commit(version):
        with txn.writing(out, owns) as stage:
            for rel, n in versions[version].items():
                (stage / rel).parent.mkdir(parents=True, exist_ok=True)
                data = content(version, rel, n)
                with open(stage / rel, "wb") as f:  # two halves: a kill between leaves a torn file
                    f.write(data[: n // 2])
                    f.flush()
                    event("write")
                    f.write(data[n // 2:])
            if mode == "hold":
                print("HOLD", flush=True)
                time.sleep(float(sys.argv[4]))

    if mode == "loop":
        print("READY", flush=True)
        while True:
            commit("B"); commit("A")
    elif mode == "read":
        with txn.reading(out):
            print("HOLD", flush=True)
            time.sleep(float(sys.argv[4]))
    else:
        commit("B")
        print("EVENTS", events, flush=True)
""").format(src=str(SRC), versions=VERSIONS, prefixes=OWNED_PREFIXES, names=OWNED_NAMES)


def child(tmp_path, out, mode, kill_at=0, *extra):
    script = tmp_path / "child.py"
    if not script.exists():
        script.write_text(CHILD)
    return subprocess.Popen([sys.executable, str(script), str(out), mode, str(kill_at),
                             *map(str, extra)], stdout=subprocess.PIPE, text=True)


def wait_line(proc) -> str:
    line = proc.stdout.readline()
    assert line, f"child exited early with {proc.wait()}"
    return line.split()[0]


def kill(proc):
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    proc.stdout.close()


def check_after_kill(out, old, new, fallback):
    """The folder as seen raw and through reading(): old or new complete output, never a mix.
    Returns the number of mixed states (0) so the test can report it."""
    raw = tree(out)
    mixed = 0
    if raw not in (old, new):
        # only the fallback has a moment without OUT (old tree aside, new one not yet in)
        mixed += not (fallback and raw is None and any(".old-" in s for s in stale(out)))
    with reading(out, timeout=5):
        seen = tree(out)
    mixed += seen not in (old, new)
    return mixed


@pytest.mark.parametrize("mode", ["exchange", "fallback"])
def test_sigkill_at_every_step_of_a_commit_leaves_old_or_new_complete_output(
        tmp_path, out, mode):
    probe = child(tmp_path, make_out(tmp_path / "probe" / "out"), mode, -1)
    n_events = int(probe.stdout.read().split()[-1])
    assert probe.wait() == 0 and n_events >= 20
    old, new = expected("A"), expected("B")
    seen = {"old": 0, "new": 0}
    for k in range(1, n_events + 1):
        proc = child(tmp_path, out, mode, k)
        assert wait_line(proc) == "PAUSE"
        kill(proc)
        assert check_after_kill(out, old, new, mode == "fallback") == 0, f"kill point {k}: a mix"
        seen["old" if tree(out) == old else "new"] += 1
        commit_in_process(out, "A")  # the next writer cleans what the killed one left
        assert stale(out) == [] and tree(out) == old
    # the kills reached both sides of the commit point
    assert seen["old"] > 0 and seen["new"] > 0, seen


def test_sigkill_at_random_moments_of_repeated_commits(tmp_path, out):
    rng = random.Random(12)
    old, new = expected("A"), expected("B")
    for trial in range(12):
        proc = child(tmp_path, out, "loop")
        assert wait_line(proc) == "READY"
        time.sleep(rng.uniform(0.0, 0.15))
        kill(proc)
        assert check_after_kill(out, old, new, False) == 0, f"trial {trial}: a mix"
        commit_in_process(out, "A")
        assert stale(out) == []


def test_stale_staging_of_a_killed_run_is_removed_by_the_next_writer(tmp_path, out):
    proc = child(tmp_path, out, "exchange", 3)
    assert wait_line(proc) == "PAUSE"
    kill(proc)
    assert [s.split("-")[0] for s in stale(out)] == [".out.staging"]
    commit_in_process(out, "B")
    assert stale(out) == [] and tree(out) == expected("B")


def _fail_on_call(monkeypatch, target, name, n, exc):
    real = getattr(target, name)
    calls = []

    def fail(*a, **k):
        calls.append(a)
        if len(calls) == n:
            raise exc
        return real(*a, **k)
    monkeypatch.setattr(target, name, fail)
    return calls


@pytest.mark.parametrize("target, name, n, fallback", [
    (os, "link", 1, False), (os, "link", 2, False), (txn.shutil, "copymode", 1, False),
    (txn, "_exchange", 1, False), (os, "rename", 1, True), (os, "rename", 2, True),
])
def test_commit_failing_half_way_leaves_the_old_output(monkeypatch, out, target, name, n,
                                                       fallback):
    if fallback:
        monkeypatch.setattr(txn, "_exchange", lambda a, b: False)
    with pytest.raises(OSError, match="injected"):
        with writing(out, owns) as stage:
            stage_version(stage, "B")
            _fail_on_call(monkeypatch, target, name, n, OSError(errno.EIO, "injected"))
    monkeypatch.undo()
    assert tree(out) == expected("A") and stale(out) == []


def test_exception_in_the_block_changes_nothing(out):
    with pytest.raises(ZeroDivisionError):
        with writing(out, owns) as stage:
            stage_version(stage, "B")
            raise ZeroDivisionError("the build failed")
    assert tree(out) == expected("A") and stale(out) == []


def test_failed_write_into_a_new_folder_removes_what_it_created(tmp_path):
    out = tmp_path / "new" / "deeper" / "out"
    with pytest.raises(RuntimeError):
        with writing(out, owns) as stage:
            stage_version(stage, "A")
            raise RuntimeError("build failed")
    assert not (tmp_path / "new").exists()
    assert sorted(os.listdir(tmp_path)) == []


def test_commit_replaces_owned_files_and_keeps_the_users(out):
    (out / "empty_user_dir").mkdir()
    os.symlink("notes.txt", out / "link_to_notes")
    commit_in_process(out, "B")
    files = tree(out)
    assert files == expected("B") | {"link_to_notes": FOREIGN["notes.txt"]}
    assert (out / "empty_user_dir").is_dir() and os.readlink(out / "link_to_notes") == "notes.txt"
    assert not (out / "fields" / "b.tif").exists() and not (out / "mesh.msh").exists()


def test_writer_waits_for_a_writer_then_commits_after_it(tmp_path, out):
    proc = child(tmp_path, out, "hold", 0, 0.5)
    assert wait_line(proc) == "HOLD"
    t0 = time.monotonic()
    commit_in_process(out, "A")  # waits (timeout 10 s) for the child's commit of B
    waited = time.monotonic() - t0
    assert proc.wait() == 0
    proc.stdout.close()
    assert tree(out) == expected("A") and waited > 0.2


def test_writer_with_short_timeout_fails_naming_the_holder_pid(tmp_path, out):
    proc = child(tmp_path, out, "hold", 0, 30)
    assert wait_line(proc) == "HOLD"
    try:
        with pytest.raises(FolderBusy, match=rf"{out}: pid {proc.pid} is writing"):
            with writing(out, owns, timeout=0.2):
                pass
    finally:
        kill(proc)
    assert tree(out) == expected("A")


def test_reader_blocks_writer_and_readers_share(tmp_path, out):
    proc = child(tmp_path, out, "read", 0, 30)
    assert wait_line(proc) == "HOLD"
    try:
        with pytest.raises(FolderBusy, match=f"pid {proc.pid}"):
            commit_with_timeout(out, 0.2)
        with reading(out, timeout=0.2) as folder:
            assert tree(folder) == expected("A")
    finally:
        kill(proc)
    commit_with_timeout(out, 0.2)


def commit_with_timeout(out, timeout):
    with writing(out, owns, timeout=timeout) as stage:
        stage_version(stage, "B")


def test_writer_blocks_reader(tmp_path, out):
    proc = child(tmp_path, out, "hold", 0, 30)
    assert wait_line(proc) == "HOLD"
    try:
        with pytest.raises(FolderBusy, match=f"pid {proc.pid}"):
            with reading(out, timeout=0.2):
                pass
    finally:
        kill(proc)


def test_reader_repairs_an_exchange_interrupted_between_its_renames(tmp_path, out):
    # the fallback commit renames OUT aside first: find the kill point right after it
    for k in range(1, 60):
        proc = child(tmp_path, out, "fallback", k)
        assert wait_line(proc) == "PAUSE"
        kill(proc)
        if not out.exists():
            break
        commit_in_process(out, "A")
    assert not out.exists()
    with reading(out) as folder:
        assert tree(folder) == expected("A")


def test_disk_full_while_staging_names_the_path(out):
    with pytest.raises(OSError, match="no space left on device while writing .*size.tif"):
        with writing(out, owns) as stage:
            raise OSError(errno.ENOSPC, "No space left on device", str(stage / "size.tif"))
    assert tree(out) == expected("A") and stale(out) == []


def test_disk_full_while_committing_names_the_path(monkeypatch, out):
    with pytest.raises(OSError, match="no space left on device while writing .*notes.txt"):
        with writing(out, owns) as stage:
            stage_version(stage, "B")
            _fail_on_call(monkeypatch, os, "link", 1,
                          OSError(errno.ENOSPC, "No space left on device", str(out / "notes.txt")))
    monkeypatch.undo()
    assert tree(out) == expected("A") and stale(out) == []


def test_gdal_style_write_failure_on_a_full_disk_says_no_space(monkeypatch, out):
    monkeypatch.setattr(txn.shutil, "disk_usage", lambda p: SimpleNamespace(free=0))
    with pytest.raises(OSError, match="no space left on device while writing .*staging"):
        with writing(out, owns):
            raise OSError("Write failed. See previous exception for details")


def test_output_path_that_is_a_file_is_refused(tmp_path):
    f = tmp_path / "out"
    f.write_text("x")
    with pytest.raises(NotADirectoryError, match=f"{f} exists and is not a folder"):
        with writing(f, owns):
            pass


def test_manifest_matches_hashlib_and_verify_finds_changed_and_missing(tmp_path):
    (tmp_path / "a").write_bytes(b"abc")
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "b").write_bytes(b"x" * 1000)
    m = manifest(tmp_path, ["a", "sub/b"], hash_limit=100)
    assert m["a"] == {"bytes": 3, "sha256": hashlib.sha256(b"abc").hexdigest()}
    assert m["sub/b"] == {"bytes": 1000,
                          "mtime_ns": os.stat(tmp_path / "sub" / "b").st_mtime_ns}
    assert verify(tmp_path, m) == []
    (tmp_path / "a").write_bytes(b"abd")  # same size, other content
    st = os.stat(tmp_path / "sub" / "b")
    os.utime(tmp_path / "sub" / "b", ns=(st.st_atime_ns, st.st_mtime_ns + 1))
    assert verify(tmp_path, m) == ["a", "sub/b"]
    (tmp_path / "a").unlink()
    assert verify(tmp_path, m | {"gone/c": {"bytes": 1, "sha256": "0"}}) == ["a", "gone/c",
                                                                            "sub/b"]
    with pytest.raises(FileNotFoundError, match="nothere"):
        manifest(tmp_path, ["nothere"])


def test_mesh_never_reuses_a_mix_the_manifest_of_a_commit_verifies_only_its_own_output(out):
    m_a = manifest(out, list(VERSIONS["A"]))
    assert verify(out, m_a) == []
    commit_in_process(out, "B")
    assert verify(out, m_a) == sorted(VERSIONS["A"])
