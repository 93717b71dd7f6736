"""Progress of long work: a bar on a terminal, plain periodic lines in a log, nothing when quiet.

A home-made bar rather than tqdm: tqdm is not a dependency yet, and what is needed here (one bar
on stderr, a line every few seconds when stderr is a file, a global quiet switch for ``-q``) is a
few dozen lines.

Examples
--------
>>> with progress(grid.ny, "distance transform", unit="rows") as bar:   # doctest: +SKIP
...     for r in range(0, grid.ny, 1024):
...         work(r)
...         bar.update(min(1024, grid.ny - r))
"""

from __future__ import annotations

import re
import sys
import time

QUIET = False
"""When True (the CLI's ``-q``), :class:`progress` writes nothing."""

_REDRAW_S = 0.1
_BAR_WIDTH = 30


def set_quiet(quiet: bool = True) -> None:
    """Silence (or restore) every :class:`progress` created from now on."""
    global QUIET
    QUIET = bool(quiet)


class progress:
    """Progress of ``total`` units of work called ``what``; a context manager.

    Parameters
    ----------
    total : int or None
        Units of work in all; None when unknown (counts are shown without a percentage).
    what : str
        What is being done, e.g. ``"write size.pos"``.
    unit : str, optional
        Name of a unit of work (``"rows"``, ``"cells"``, ``"curves"``).
    stream : file-like, optional
        Where to write; default ``sys.stderr``. A bar is drawn when it is a terminal
        (``isatty()``), else one plain line every ``interval`` seconds and a last line when
        the work ends, if any line was written.
    interval : float, optional
        Seconds between the plain lines (non-terminal streams).
    delay : float, optional
        Seconds before a bar first appears on a terminal: work shorter than that leaves no
        trace, so many small writes do not stack up bars.
    """

    def __init__(self, total, what: str, unit: str = "items", stream=None, interval: float = 5.0,
                 delay: float = 1.0):
        self.total = int(total) if total else None
        self.what, self.unit, self.interval = what, unit, float(interval)
        self.delay = float(delay)
        self.stream = sys.stderr if stream is None else stream
        self.quiet = QUIET
        isatty = getattr(self.stream, "isatty", None)
        self.terminal = bool(isatty and isatty())
        self.done = 0
        self.start = self._last = time.monotonic()
        self._lines = 0

    def __enter__(self) -> progress:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close(failed=exc_type is not None)

    def update(self, n: int = 1) -> None:
        """Count ``n`` more units done."""
        self.set(self.done + n)

    def set(self, done: int) -> None:
        """Set the units done so far to ``done``."""
        self.done = int(done)
        if self.quiet:
            return
        now = time.monotonic()
        if self.terminal:
            due = now - self.start >= self.delay and (not self._lines
                                                      or now - self._last >= _REDRAW_S)
        else:
            due = now - self._last >= self.interval
        if due:
            self._last = now
            self._write(now)

    def close(self, failed: bool = False) -> None:
        """End the bar: its final state and a newline on a terminal, a last line off one, if
        anything was drawn at all."""
        if self.quiet:
            return
        elapsed = time.monotonic() - self.start
        if self.terminal and self._lines:
            if not failed:
                self._write(time.monotonic())
            self.stream.write("\n")
        elif self._lines and not self.terminal:
            end = "stopped" if failed else "done"
            self.stream.write(f"{self.what}: {end}, {self.done:,} {self.unit} in {elapsed:.0f} s\n")
        self.stream.flush()

    def _write(self, now: float) -> None:
        elapsed = now - self.start
        counts = f"{self.done:,}" + (f"/{self.total:,}" if self.total else "") + f" {self.unit}"
        fraction = min(self.done / self.total, 1.0) if self.total else None
        left = ""
        if fraction and fraction < 1:
            left = f", about {elapsed * (1 - fraction) / fraction:.0f} s left"
        if self.terminal:
            bar = ""
            if fraction is not None:
                full = round(_BAR_WIDTH * fraction)
                bar = f"[{'#' * full}{'.' * (_BAR_WIDTH - full)}] {100 * fraction:3.0f}% "
            self.stream.write(f"\r{self.what}: {bar}{counts}, {elapsed:.0f} s{left}\x1b[K")
        else:
            pct = f"{100 * fraction:.0f}% " if fraction is not None else ""
            self.stream.write(f"{self.what}: {pct}({counts}) after {elapsed:.0f} s{left}\n")
        self._lines += 1
        self.stream.flush()


# "Info    : [ 10%] Meshing curve 12 (Line)" on gmsh's terminal; its logger (gmsh.logger.get)
# drops the percentage: "Info: Meshing curve 12 (Line)", then "Progress: Meshing 1D...".
_PERCENT = re.compile(r"^\s*Info\s*:\s*\[\s*(\d+)%\]")
_STAGE = re.compile(r"^\s*Info\s*:\s*(Done meshing|Meshing) ([123]D)\b")
_ENTITY = re.compile(r"^\s*Info\s*:\s*(?:\[\s*\d+%\]\s*)?Meshing (curve|surface|volume) \d+")


def gmsh_fraction(message: str) -> float | None:
    """Fraction done of gmsh's current meshing stage, read off one of its messages.

    Parameters
    ----------
    message : str
        One line of gmsh output, as printed on its terminal (``"Info    : [ 10%] Meshing curve
        12 (Line)"``) or as returned by ``gmsh.logger.get()`` (``"Info: Meshing 1D..."``).

    Returns
    -------
    float or None
        0 at ``"Meshing 1D..."`` (2D, 3D), the percentage / 100 of a ``"[ 10%]"`` line, 1 at
        ``"Done meshing 1D"``; None for any other message (the logger's per-entity lines carry
        no percentage: count them with :class:`GmshProgress`).
    """
    stage = _STAGE.match(message)
    if stage:
        return 1.0 if stage.group(1) == "Done meshing" else 0.0
    percent = _PERCENT.match(message)
    return int(percent.group(1)) / 100 if percent else None


class GmshProgress:
    """Feed gmsh's messages one at a time; draws one :class:`progress` per meshing stage.

    Parameters
    ----------
    entities : dict, optional
        Number of entities per stage, ``{"1D": curves, "2D": surfaces}``: with them the
        logger's percentage-free lines (``"Info: Meshing curve 12 (Line)"``) are counted;
        without them only terminal lines with ``[ 10%]`` move the bar.
    stream : file-like, optional
        As for :class:`progress`.
    """

    def __init__(self, entities: dict | None = None, stream=None):
        self.entities = dict(entities or {})
        self.stream = stream
        self.bar = None
        self.stage = None
        self._started = 0

    def feed(self, message: str) -> float | None:
        """Take one gmsh message; returns the fraction done of the current stage, or None."""
        stage = _STAGE.match(message)
        if stage:
            if self.bar is not None:
                self.bar.close()
            self.bar = None
            self._started = 0
            if stage.group(1) == "Meshing":
                self.stage = stage.group(2)
                count = self.entities.get(self.stage)
                unit = {"1D": "curves", "2D": "surfaces", "3D": "volumes"}[self.stage]
                self.bar = progress(count or 100, f"gmsh {self.stage}",
                                    unit=unit if count else "%", stream=self.stream)
            return 1.0 if stage.group(1) == "Done meshing" else 0.0
        if self.bar is None:
            return None
        fraction = gmsh_fraction(message)
        if fraction is not None:
            self.bar.set(round(fraction * self.bar.total))
        elif _ENTITY.match(message) and self.entities.get(self.stage):
            # the line announces entity k: k - 1 are done
            self.bar.set(self._started)
            self._started += 1
            fraction = self.bar.done / self.bar.total
        return fraction

    def close(self) -> None:
        """End a bar left open (gmsh stopped before ``"Done meshing"``)."""
        if self.bar is not None:
            self.bar.close(failed=True)
            self.bar = None
