"""Figures drawn in a process of their own (``python -m rasterfield._drawer``), on the other core.

``rasterfield mesh`` starts one at its beginning: matplotlib is imported there while the build
runs, size.png is drawn while gmsh meshes and mesh.png while the report is computed. On a
thread the drawing (Python-heavy) would hold the GIL against the build and the report (measured
on the base scene of ``benchmarks/bench_mesh_peer.py``: 3.9 s in line, 5.3 s with a drawing
thread, 3.1-3.6 s with this process). A plain child process, not :mod:`multiprocessing`: a
spawned worker imports the caller's main module again, which re-runs a user's script that has
no ``if __name__ == "__main__"`` guard.

Jobs are ``(function, args, kwargs)`` pickled to the child's stdin, in order; the child draws
each into memory and answers with its wall time and the PNG, or the exception it raised. A
thread here sends them, reads the answers and writes the files (atomically), so that the caller
never waits for the pipe, and a child that outlives its killed parent writes nothing: it drew
into the parent's staging folder once, while the next run was removing it (tests/test_faults.py
found the staging left).
"""

from __future__ import annotations

import io
import os
import pickle
import subprocess
import sys
import time
from pathlib import Path

from rasterfield.io._atomic import atomic_path
from rasterfield.io._diskfull import disk_full_errors
from rasterfield.timing import Timings


class Drawer:
    """The drawing process, as a context manager. :meth:`submit` queues a figure (a stage of
    ``timings``, measured in the child; ``names`` lists them). Leaving the block waits for every
    job and raises the first job's error; after an error in the block it waits too (nothing
    writes into a folder the caller is about to discard), and the block's error is raised."""

    def __init__(self, timings: Timings):
        from concurrent.futures import ThreadPoolExecutor

        self._timings = timings
        self._jobs: list = []
        self.names: list[str] = []
        # the child imports what this process imports, from where it imports it
        env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in sys.path if p)}
        self._child = subprocess.Popen([sys.executable, "-m", "rasterfield._drawer"],
                                       stdin=subprocess.PIPE, stdout=subprocess.PIPE, env=env)
        self._sender = ThreadPoolExecutor(1, thread_name_prefix="rasterfield-drawer")

    def submit(self, stage: str, fn, path, *args, **kwargs) -> None:
        """``fn(path, *args, **kwargs)``, a function of :mod:`rasterfield.plot`: drawn there
        into memory, written to ``path`` here."""
        self.names.append(stage)
        self._jobs.append((stage, self._sender.submit(self._call, fn, Path(path), args,
                                                      kwargs)))

    def prepare(self, stage: str, fn, *args, **kwargs) -> None:
        """``fn(*args, **kwargs)`` there, writing nothing: work a later figure builds on
        (:func:`rasterfield.plot.make_frame`)."""
        self.names.append(stage)
        self._jobs.append((stage, self._sender.submit(self._call, fn, None, args, kwargs)))

    def _call(self, fn, path: Path | None, args, kwargs) -> float:
        try:
            pickle.dump((fn, args, kwargs, path is not None), self._child.stdin,
                        pickle.HIGHEST_PROTOCOL)
            self._child.stdin.flush()
            ok, value = pickle.load(self._child.stdout)
        except (BrokenPipeError, EOFError):  # its traceback, if any, is on stderr
            raise RuntimeError(f"the drawing process ended (exit code {self._child.wait()}) "
                               "before it drew the figure") from None
        if not ok:
            raise value
        seconds, png = value
        if path is not None:
            with atomic_path(path) as tmp, disk_full_errors(path):
                tmp.write_bytes(png)
        return seconds

    def __enter__(self):
        return self

    def __exit__(self, kind, exc, tb):
        try:
            for stage, job in self._jobs:
                if kind is None:
                    self._timings.stages[stage] = job.result()
                else:
                    job.exception()
        finally:
            self._sender.shutdown(wait=True)
            self._child.stdin.close()
            self._child.wait()
            self._child.stdout.close()
        return False


def main() -> None:
    """The child: import matplotlib, then run the jobs from stdin until it closes."""
    import matplotlib.backends.backend_agg  # noqa: F401
    import matplotlib.figure  # noqa: F401

    import rasterfield.plot  # noqa: F401

    jobs, answers = sys.stdin.buffer, sys.stdout.buffer
    sys.stdout = sys.stderr  # nothing printed may corrupt the answers
    while True:
        try:
            fn, args, kwargs, draws = pickle.load(jobs)
        except EOFError:
            os._exit(0)  # every answer is sent: no interpreter teardown to wait for
        t0 = time.perf_counter()
        try:
            png = io.BytesIO() if draws else None
            fn(*((png,) if draws else ()), *args, **kwargs)
            answer = (True, (time.perf_counter() - t0, png.getvalue() if draws else None))
        except Exception as exc:  # sent back, raised there
            answer = (False, exc)
        pickle.dump(answer, answers, pickle.HIGHEST_PROTOCOL)
        answers.flush()


if __name__ == "__main__":
    main()
