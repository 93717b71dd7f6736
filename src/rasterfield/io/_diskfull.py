"""Turn the many ways a full disk shows up in a writer into one ``OSError`` that says so.

Python's ``open().write`` raises ``OSError(ENOSPC)``, ``numpy.ndarray.tofile`` raises an
``OSError`` without an errno ("N requested and M written"), and GDAL raises
``RasterioIOError("Write failed. See previous exception for details")`` or, when the failing
write is a flush of its block cache, reports nothing at all. The free space left on the device
is what all of them have in common.
"""

from __future__ import annotations

import contextlib
import errno
import os
from pathlib import Path

# Below this many free bytes a failed (or suspicious) write is taken as a full disk: a failing
# write leaves at most one buffer (a 256 x 256 float32 tile is 256 KiB) unused.
NEARLY_FULL = 1 << 20


def free_bytes(path) -> int | None:
    """Bytes free to this user on the file system of ``path`` (a file or folder), or None."""
    folder = Path(path)
    while not folder.is_dir():
        if folder.parent == folder:
            return None
        folder = folder.parent
    try:
        st = os.statvfs(folder)
    except OSError:
        return None
    return st.f_bavail * st.f_frsize


def is_disk_full(path, exc: BaseException | None = None) -> bool:
    """Whether ``exc`` (or, without one, the state of the device) means the device of ``path``
    is full: ``ENOSPC`` anywhere in the exception's chain, or less than :data:`NEARLY_FULL`
    bytes free."""
    seen = exc
    while seen is not None:
        if getattr(seen, "errno", None) == errno.ENOSPC:
            return True
        seen = seen.__cause__ or seen.__context__
    free = free_bytes(path)
    return free is not None and free < NEARLY_FULL


def disk_full_error(path) -> OSError:
    """The ``OSError(ENOSPC)`` that names ``path`` and the free space left beside it."""
    free = free_bytes(path)
    left = f"{free:,} B free" if free is not None else "free space unknown"
    return OSError(errno.ENOSPC, f"no space left on device while writing {path} ({left} on "
                                 f"{Path(path).parent}); nothing was written there", str(path))


@contextlib.contextmanager
def disk_full_errors(path):
    """Re-raise an ``OSError`` or rasterio error of the block as :func:`disk_full_error` when
    the device of ``path`` is full; other errors pass unchanged.

    Put it inside :func:`~rasterfield.io._atomic.atomic_path` so the check runs while the
    temporary file still holds its space.
    """
    from rasterio.errors import RasterioError

    try:
        yield
    except (OSError, RasterioError) as exc:
        if is_disk_full(path, exc):
            raise disk_full_error(path) from exc
        raise
