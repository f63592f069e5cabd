"""Writing result files whole: to a temporary file beside the target, then renamed."""
from __future__ import annotations

import errno
import os
import stat
import tempfile
from pathlib import Path

__all__ = ["atomic_write"]


def atomic_write(path: str | Path, data: bytes | str) -> Path:
    """Write ``data`` to ``path`` so that a failure leaves the previous file intact.

    The data goes to a temporary file in the target's folder (created if missing),
    is flushed to disk and renamed over the target.  A symbolic link is followed:
    the file it points to is replaced and the link is kept.  An existing file keeps
    its permission bits; a new one gets ``0o644``.  A character device or a pipe
    (``/dev/null``, ``/dev/stdout``) is written to directly, as it cannot be
    replaced; a pipe without a reader is an error rather than a wait.  A read-only file, a folder or
    another kind of special file raises :class:`OSError` naming ``path`` before
    anything is written.
    """
    path = Path(path)
    payload = data.encode("utf-8") if isinstance(data, str) else bytes(data)
    try:
        st = os.stat(path)                                   # follows links
    except FileNotFoundError:
        st = None
    except NotADirectoryError:
        raise NotADirectoryError(errno.ENOTDIR, "a part of the path is a file, not a folder", str(path)) from None
    if st is not None and stat.S_ISDIR(st.st_mode):
        raise IsADirectoryError(errno.EISDIR, "is a folder, not a file", str(path))
    if st is not None and (stat.S_ISCHR(st.st_mode) or stat.S_ISFIFO(st.st_mode)):
        _write_stream(path, payload)
        return path
    if st is not None and not stat.S_ISREG(st.st_mode):
        raise OSError(errno.EINVAL, "is a special file, not a regular file", str(path))
    if st is not None and not os.access(path, os.W_OK):
        raise PermissionError(errno.EACCES, "the file is read-only", str(path))
    target = Path(os.path.realpath(path)) if path.is_symlink() else path
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", dir=target.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(payload)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, stat.S_IMODE(st.st_mode) if st is not None else 0o644)
        os.replace(tmp, target)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def _write_stream(path: Path, payload: bytes) -> None:
    """Write to a device or pipe; opening a pipe without a reader fails (ENXIO) instead of blocking."""
    try:
        fd = os.open(path, os.O_WRONLY | os.O_NONBLOCK)
    except OSError as exc:
        if exc.errno == errno.ENXIO:
            raise OSError(errno.ENXIO, "a pipe that nobody reads", str(path)) from None
        raise
    try:
        os.set_blocking(fd, True)
        view = memoryview(payload)
        while view:
            view = view[os.write(fd, view):]
    finally:
        os.close(fd)
