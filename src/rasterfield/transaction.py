"""Output folders written as one transaction, one writer at a time.

A writer (build, mesh) stages everything it writes into a fresh sibling folder and commits it as
one step, so a reader (mesh reading a build, compare, a user's script) sees the previous complete
output or the new complete output, never parts of both, under the file names users know.

How it is done, for ``OUT = parent/name``:

- **Lock.** ``parent/.name.lock``, an advisory ``flock`` lock: exclusive for writers
  (:func:`writing`), shared for readers (:func:`reading`). It lives beside OUT, not inside it, so
  it survives the exchange of the folders. The lock is released by the kernel when its holder
  dies, so a killed run never leaves the folder locked. A process waiting longer than
  ``timeout`` raises :class:`FolderBusy` naming the pid(s) holding the lock (read from
  ``/proc/locks``). Locks do not nest: a writer already has the folder to itself and must not
  call :func:`reading` on it.
- **Staging.** ``parent/.name.staging-<pid>``: on the same filesystem as OUT, so the commit is a
  rename. Before the commit the files of OUT that the writer does not own (``owns(relpath)`` is
  false) and did not stage are hard-linked into it (copied where the filesystem has no hard
  links), so the staged tree is the complete new OUT: (files of OUT not owned) + (everything
  staged; a staged file wins over an unowned one of the same name).
- **Commit.** Linux ``renameat2(RENAME_EXCHANGE)`` swaps the staged tree and OUT atomically; the
  staging name then holds the old tree, which is deleted. Where the call is missing or the
  filesystem refuses it, OUT is renamed aside to ``parent/.name.old-<pid>`` and the staged tree
  renamed in; a run killed between those two renames leaves no OUT, and the next writer or reader
  renames the old tree back (the old complete state). A new OUT is a plain rename.
- **Stale files.** Staging folders and old trees of killed runs are removed by the next
  :func:`writing` on the folder (readers only repair an interrupted exchange).
- **Failure.** On an exception in the block or the commit, OUT is untouched, the staging folder
  removed, and folders this call created (OUT's missing parents; OUT itself only appears at the
  commit) are removed again. ``ENOSPC`` becomes an ``OSError`` saying "no space left on device"
  with the path; so does any other ``OSError`` raised while the filesystem has less than 1 MiB
  free (GDAL reports a full disk as "Write failed").

The guarantee is against killed processes (SIGKILL at any moment), not power loss: files are not
fsynced, which would cost more than the build's own writes on slow disks.

:func:`manifest` and :func:`verify` fingerprint files for reuse checks: SHA-256 of files up to
:data:`HASH_LIMIT` bytes, size + modification time (ns) above it (SHA-256 ran at 1.1 GB/s
on this machine; a 10000^2 build holds several GB). The commit moves files without rewriting them,
so their modification times survive it.
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import fcntl
import hashlib
import logging
import os
import shutil
import time
from pathlib import Path

log = logging.getLogger(__name__)

HASH_LIMIT = 256 * 2**20  # bytes: larger files are fingerprinted by size and mtime_ns
_LOW_SPACE = 2**20  # bytes free below which an OSError without errno is taken as a full disk
_POLL = 0.05  # s between attempts to take a busy lock
_AT_FDCWD = -100
_RENAME_EXCHANGE = 2


class FolderBusy(RuntimeError):
    """Another process holds the lock of an output folder for longer than the timeout."""


def _names(out_dir):
    if not os.fspath(out_dir).strip():  # realpath("") is the current folder
        raise ValueError("output folder: an empty path names no folder")
    out = Path(os.path.realpath(os.fspath(out_dir)))
    if out.parent == out or not out.name:
        raise ValueError(f"output folder {os.fspath(out_dir)!r}: not a folder one can write into")
    return out, out.parent / f".{out.name}.lock"


def _holders(fd) -> list[int]:
    """Pids holding a flock lock on the file open as ``fd`` (empty where /proc/locks is absent)."""
    st = os.fstat(fd)
    key = f"{os.major(st.st_dev):02x}:{os.minor(st.st_dev):02x}:{st.st_ino}"
    pids = []
    try:
        with open("/proc/locks") as f:
            for line in f:
                parts = line.split()
                if len(parts) >= 6 and parts[1] == "FLOCK" and parts[5] == key \
                        and parts[4].isdigit():
                    pids.append(int(parts[4]))
    except OSError:
        pass
    return sorted(set(pids))


@contextlib.contextmanager
def _locked(out: Path, lock_path: Path, mode: int, timeout: float, created: list):
    """Hold ``flock(mode)`` on ``lock_path``; yields the open file descriptor.

    The lock file may be unlinked by a writer that leaves no OUT behind, so after taking the lock
    its inode is checked against the path's and the attempt redone on a mismatch.
    """
    deadline = time.monotonic() + timeout
    if not lock_path.parent.is_dir():
        missing = [p for p in [lock_path.parent, *lock_path.parent.parents] if not p.exists()]
        lock_path.parent.mkdir(parents=True, exist_ok=True)
        created.extend(missing)  # deepest first: the order they are removed in
    while True:
        fd = os.open(lock_path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        try:
            while True:
                try:
                    fcntl.flock(fd, mode | fcntl.LOCK_NB)
                    break
                except BlockingIOError:
                    if time.monotonic() >= deadline:
                        pids = _holders(fd)
                        who = (f"pid {', '.join(map(str, pids))}" if pids
                               else "another process")
                        raise FolderBusy(
                            f"{out}: {who} is writing or reading this folder "
                            f"(lock {lock_path}); waited {timeout:g} s") from None
                    time.sleep(_POLL)
            try:
                same = os.stat(lock_path).st_ino == os.fstat(fd).st_ino
            except FileNotFoundError:
                same = False
            if same:
                break
        except BaseException:
            os.close(fd)
            raise
        os.close(fd)
    try:
        yield fd
    finally:
        os.close(fd)


def _siblings(out: Path, kind: str) -> list[Path]:
    return sorted(out.parent.glob(f".{out.name}.{kind}-*"))


def _repair(out: Path):
    """Undo an exchange interrupted between its two renames: OUT missing, its old tree aside."""
    old = _siblings(out, "old")
    if old and not out.exists():
        # one writer at a time: at most one old tree can be waiting to go back
        os.rename(old[-1], out)
        log.warning("%s: restored the previous output from %s (a run was killed while "
                    "committing)", out, old[-1].name)


def _clean_stale(out: Path):
    for p in _siblings(out, "old") + _siblings(out, "staging"):
        shutil.rmtree(p, onerror=_warn_rmtree)


def _warn_rmtree(func, path, exc_info):
    log.warning("could not remove %s: %s", path, exc_info[1])


def _is_full(exc: OSError, path) -> bool:
    if exc.errno == errno.ENOSPC:
        return True
    if exc.errno is None:
        try:
            return shutil.disk_usage(path).free < _LOW_SPACE
        except OSError:
            return False
    return False


def _disk_full(exc: OSError, where) -> OSError:
    path = exc.filename or where
    return OSError(errno.ENOSPC, f"no space left on device while writing {path}: "
                                 "free some space or write elsewhere", os.fspath(path))


def _exchange(a: Path, b: Path) -> bool:
    """Swap two existing paths atomically with renameat2; False where that is not available."""
    try:
        renameat2 = ctypes.CDLL(None, use_errno=True).renameat2
    except AttributeError:
        return False
    renameat2.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p,
                          ctypes.c_uint]
    if renameat2(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE) == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.ENOSYS, errno.EINVAL, errno.ENOTSUP):
        return False
    raise OSError(err, os.strerror(err), os.fspath(a), None, os.fspath(b))


def _keep_unowned(out: Path, stage: Path, owns):
    """Hard-link (or copy) into ``stage`` the files of ``out`` that the writer does not own."""
    for root, dirs, files in os.walk(out):
        rel_root = Path(root).relative_to(out)
        for d in dirs:
            src = Path(root) / d
            rel = (rel_root / d).as_posix()
            if not os.path.islink(src) and not any(os.scandir(src)) and not owns(rel):
                (stage / rel).mkdir(parents=True, exist_ok=True)
        for name in files + [d for d in dirs if os.path.islink(Path(root) / d)]:
            rel = (rel_root / name).as_posix()
            dst = stage / rel
            if owns(rel) or os.path.lexists(dst):
                continue
            dst.parent.mkdir(parents=True, exist_ok=True)
            src = Path(root) / name
            try:
                os.link(src, dst, follow_symlinks=False)
            except OSError as exc:
                if exc.errno not in (errno.EXDEV, errno.EPERM, errno.EMLINK, errno.ENOTSUP):
                    raise
                shutil.copy2(src, dst, follow_symlinks=False)


def _commit(out: Path, stage: Path, owns):
    if out.exists():
        _keep_unowned(out, stage, owns)
        shutil.copymode(out, stage)
        if _exchange(stage, out):
            shutil.rmtree(stage, onerror=_warn_rmtree)  # now the old tree
            return
        old = out.parent / f".{out.name}.old-{os.getpid()}"
        os.rename(out, old)
        try:
            os.rename(stage, out)
        except BaseException:
            os.rename(old, out)
            raise
        shutil.rmtree(old, onerror=_warn_rmtree)
    else:
        os.rename(stage, out)


@contextlib.contextmanager
def writing(out_dir, owns, timeout: float = 10.0):
    """Write into ``out_dir`` as one transaction, alone.

    Takes the folder's exclusive lock (waiting up to ``timeout`` s), repairs an interrupted commit
    and removes the staging of killed runs, then yields a fresh empty staging folder on the same
    filesystem. On normal exit the staged tree is committed as one step: OUT then holds exactly
    the files of OUT that ``owns`` does not match plus everything staged. On an exception nothing
    in OUT changes, the staging is removed, and so are the folders this call created.

    Parameters
    ----------
    out_dir : str or Path
        The output folder OUT (created at the commit if missing; a symlink is followed).
    owns : callable
        ``owns(relpath) -> bool`` for a POSIX relative path of a file (or an empty folder) of OUT:
        true where this writer replaces it (its own outputs and the files that depend on them),
        false for files it must leave alone (those rasterfield did not write).
    timeout : float
        Seconds to wait for another writer or reader to finish.

    Yields
    ------
    Path
        The staging folder: write the new outputs into it, with OUT's relative paths.

    Raises
    ------
    FolderBusy
        The lock is held longer than ``timeout`` (the message names OUT and the holder's pid).
    OSError
        "no space left on device" and the path, when the disk fills while staging or committing.
    """
    out, lock_path = _names(out_dir)
    if out.exists() and not out.is_dir():
        raise NotADirectoryError(errno.ENOTDIR, f"output folder {out} exists and is not a folder",
                                 os.fspath(out))
    created: list[Path] = []
    with _locked(out, lock_path, fcntl.LOCK_EX, timeout, created):
        try:
            _repair(out)
            _clean_stale(out)
            stage = out.parent / f".{out.name}.staging-{os.getpid()}"
            try:
                stage.mkdir()
                yield stage
                _commit(out, stage, owns)
            except OSError as exc:
                if _is_full(exc, out.parent):
                    raise _disk_full(exc, stage) from exc
                raise
            finally:
                if stage.exists():
                    shutil.rmtree(stage, onerror=_warn_rmtree)
        finally:
            if not out.exists():
                # nothing committed into a folder that did not exist: leave no trace of the call
                with contextlib.suppress(FileNotFoundError):
                    lock_path.unlink()
                for p in created:
                    with contextlib.suppress(OSError):
                        p.rmdir()


@contextlib.contextmanager
def reading(out_dir, timeout: float = 10.0):
    """Read ``out_dir`` while no writer commits into it (shared lock; many readers at once).

    Waits up to ``timeout`` s for a writer to finish, then raises :class:`FolderBusy` naming the
    pid holding the lock. An exchange interrupted by a killed writer is repaired first, so a
    reader always sees a complete output (or no folder, where none was ever committed).

    Yields
    ------
    Path
        The folder (symlinks resolved).
    """
    out, lock_path = _names(out_dir)
    if not out.parent.is_dir():
        yield out
        return
    created: list[Path] = []
    if _siblings(out, "old") and not out.exists():
        with _locked(out, lock_path, fcntl.LOCK_EX, timeout, created):
            _repair(out)
    with _locked(out, lock_path, fcntl.LOCK_SH, timeout, created):
        yield out


def manifest(folder, relpaths, hash_limit: int = HASH_LIMIT) -> dict:
    """Fingerprint of files for reuse checks.

    Parameters
    ----------
    folder : str or Path
    relpaths : iterable of str
        POSIX paths relative to ``folder``.
    hash_limit : int
        Files up to this many bytes are hashed; larger ones are recorded by size and mtime.

    Returns
    -------
    dict
        ``relpath -> {"bytes": n, "sha256": hex}`` for files up to ``hash_limit`` bytes,
        ``relpath -> {"bytes": n, "mtime_ns": t}`` above it.

    Raises
    ------
    FileNotFoundError
        A listed file is missing (its path is named).
    """
    folder = Path(folder)
    out = {}
    for rel in relpaths:
        path = folder / rel
        st = path.stat()
        if st.st_size > hash_limit:
            out[rel] = {"bytes": st.st_size, "mtime_ns": st.st_mtime_ns}
        else:
            out[rel] = {"bytes": st.st_size, "sha256": _sha256(path)}
    return out


def verify(folder, manifest: dict) -> list[str]:
    """The relative paths of ``manifest`` that are missing from ``folder`` or differ (sorted)."""
    folder = Path(folder)
    bad = []
    for rel, want in manifest.items():
        path = folder / rel
        try:
            st = path.stat()
        except (FileNotFoundError, NotADirectoryError):
            bad.append(rel)
            continue
        if st.st_size != want.get("bytes"):
            bad.append(rel)
        elif "sha256" in want:
            if _sha256(path) != want["sha256"]:
                bad.append(rel)
        elif st.st_mtime_ns != want.get("mtime_ns"):
            bad.append(rel)
    return sorted(bad)


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while chunk := f.read(2**22):
            h.update(chunk)
    return h.hexdigest()
