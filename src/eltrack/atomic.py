"""Write files whole or not at all."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

__all__ = ["atomic_path", "check_writable"]


@contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success rename it over ``path``.

    An exception (or an interrupt) leaves no partial file: the temporary one is removed and
    any previous ``path`` is untouched. ``os.replace`` is atomic within one file system.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        # mkstemp creates the file private (0600); give it the permissions an ordinary file
        # of this user would have, then flush it to disk before it takes the final name.
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp_path, 0o666 & ~umask)
        with open(tmp_path, "rb+") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp_path, path)
    finally:
        tmp_path.unlink(missing_ok=True)


def check_writable(folder: str | Path) -> None:
    """Raise OSError unless files can be written in ``folder``, which need not exist yet.

    Probed, not inferred from permission bits (root passes those, and a folder under /proc
    still cannot be made): a temporary folder is made, and removed, in ``folder`` or its
    nearest existing parent. Nothing is left behind; ``folder`` itself is made by whatever
    writes into it.
    """
    existing = Path(folder)
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if not existing.is_dir():
        raise NotADirectoryError(f"{existing} is not a folder")
    os.rmdir(tempfile.mkdtemp(prefix=".eltrack-write-test-", dir=existing))
