"""Files that survive a power cut: atomic replacement and fsync, in one place.

``write()`` + ``close()`` + ``os.replace`` is atomic against a crash of the process but not
against a power cut: the data may still sit in the page cache when the rename is already on
disk, and after the reboot the file is empty or half old, half new. :func:`write_atomic` is
the full recipe: a temporary file in the SAME directory (a rename across file systems is a
copy), written, ``fsync``'d, renamed over the target, and the directory ``fsync``'d so the
rename itself is on disk. A failure at any step leaves the old file as it was and removes
the temporary one.

Every metadata.yaml, trial summary and campaign state file of the project is written through
:func:`write_atomic`; the bag writer calls :func:`fsync` at each flush. ROS-free.
"""

from __future__ import annotations

import os
from pathlib import Path
import tempfile

from sgi_common.errors import SgiError

__all__ = ['DurableWriteError', 'fsync', 'fsync_directory', 'write_atomic']


class DurableWriteError(SgiError, OSError):
    """A durable write failed; the message names the file and the OS error. The old file,
    if any, is unchanged."""


def fsync(fd: int) -> None:
    """``os.fsync(fd)``: the file's data and metadata are on the storage device.

    The one call site of ``os.fsync`` in the project's writers (tests count the calls).
    """
    os.fsync(fd)


def fsync_directory(path: str | os.PathLike[str]) -> None:
    """fsync directory ``path``, so that entries created or renamed in it survive a power
    cut (POSIX; on a platform where a directory cannot be opened this is a no-op)."""
    try:
        fd = os.open(os.fspath(path), os.O_RDONLY | getattr(os, 'O_DIRECTORY', 0))
    except (PermissionError, IsADirectoryError):  # e.g. Windows: directories not openable
        return
    try:
        fsync(fd)
    finally:
        os.close(fd)


def write_atomic(path: str | os.PathLike[str], data: bytes | str, *,
                 mode: int = 0o644) -> Path:
    """Replace ``path`` with ``data`` (str is written as UTF-8) so that after a crash or a
    power cut the file holds either the old content or the new one, never a mix.

    ``mode``: the permission bits of the new file, set exactly (the umask does not apply).
    Raises :class:`DurableWriteError` (an OSError) naming the file; the old file is then
    intact and no temporary file is left behind.
    """
    target = Path(path)
    payload = data.encode('utf-8') if isinstance(data, str) else bytes(data)
    directory = target.parent
    try:
        fd, tmp_name = tempfile.mkstemp(prefix=f'.{target.name}.', suffix='.tmp',
                                        dir=directory)
    except OSError as exc:
        raise DurableWriteError(f'{target}: cannot create a temporary file in {directory} '
                                f'({exc.strerror or exc})') from exc
    tmp = Path(tmp_name)
    try:
        try:
            with os.fdopen(fd, 'wb') as stream:
                stream.write(payload)
                stream.flush()
                os.chmod(tmp, mode)
                fsync(stream.fileno())
            os.replace(tmp, target)
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
        fsync_directory(directory)
    except OSError as exc:
        raise DurableWriteError(f'{target}: durable write failed ({exc.strerror or exc})') \
            from exc
    return target
