"""Temporary folders the grader makes, removed whatever student code left in them.

Student code writes in its workspace (and, in ``user`` mode, in the shared scratch folders), so a
folder the grader removes may hold anything its sandbox user can make: folders nested thousands
deep (``shutil.rmtree`` recurses, and Python 3.11's raises ``RecursionError`` at about 1,000; a
path that deep is also longer than the kernel takes), folders without permissions, symbolic
links to anywhere, files of another uid. ``remove_tree`` removes all of it without recursion,
with no path longer than one name (it works through folder descriptors and moves deeper folders
up to the top before emptying them), never follows a link, and gives a folder back its owner's
permissions where it must.
"""

from __future__ import annotations

import contextlib
import errno
import os
import secrets
import stat
import tempfile
from collections.abc import Iterator
from pathlib import Path

_FOLDER = os.O_RDONLY | os.O_DIRECTORY | os.O_NOFOLLOW | os.O_CLOEXEC


def _open_folder(name: str, parent: int) -> int:
    """Open the folder ``name`` of ``parent``, making it listable first if it is not."""
    try:
        fd = os.open(name, _FOLDER, dir_fd=parent)
    except PermissionError:  # a 000 folder (only where the grader is not root)
        os.chmod(name, 0o700, dir_fd=parent)  # a folder, not a link: lstat said so
        fd = os.open(name, _FOLDER, dir_fd=parent)
    if os.fstat(fd).st_mode & 0o700 != 0o700 and os.geteuid() != 0:
        os.fchmod(fd, 0o700)  # so its entries can be removed
    return fd


def _empty(fd: int, top: int) -> None:
    """Remove every entry of the folder ``fd`` but its subfolders, which move to ``top``."""
    with os.scandir(fd) as entries:
        names = [(entry.name, entry.is_dir(follow_symlinks=False)) for entry in entries]
    for name, is_folder in names:
        if not is_folder:
            os.unlink(name, dir_fd=fd)
            continue
        while True:  # a fresh name at the top: folders never nest deeper than two
            try:
                os.rename(name, f".remove-{secrets.token_hex(8)}", src_dir_fd=fd,
                          dst_dir_fd=top)
                break
            except PermissionError:  # moving a folder rewrites its '..': it must be writable
                os.chmod(name, 0o700, dir_fd=fd)
            except OSError as error:
                if error.errno not in (errno.EEXIST, errno.ENOTEMPTY, errno.ENOTDIR):
                    raise


def remove_tree(path: str | os.PathLike[str]) -> None:
    """Delete ``path`` and everything under it (see the module's docstring); a missing path is
    fine. Raises ``OSError`` only if something could not be removed."""
    path = os.path.abspath(path)
    try:
        if not stat.S_ISDIR(os.lstat(path).st_mode):
            os.unlink(path)
            return
    except FileNotFoundError:
        return
    parent = os.open(os.path.dirname(path), _FOLDER)
    try:
        name = os.path.basename(path)
        top = _open_folder(name, parent)
        try:
            _empty(top, top)
            while True:  # each round empties the folders moved up by the last one
                with os.scandir(top) as entries:
                    moved = [entry.name for entry in entries]
                if not moved:
                    break
                for folder in moved:
                    fd = _open_folder(folder, top)
                    try:
                        _empty(fd, top)
                    finally:
                        os.close(fd)
                    os.rmdir(folder, dir_fd=top)
        finally:
            os.close(top)
        os.rmdir(name, dir_fd=parent)
    finally:
        os.close(parent)


@contextlib.contextmanager
def temporary_folder(prefix: str) -> Iterator[Path]:
    """A fresh folder in the temporary folder, removed with ``remove_tree`` when left."""
    folder = Path(tempfile.mkdtemp(prefix=prefix))
    try:
        yield folder
    finally:
        remove_tree(folder)
