"""Output folders written whole or not at all: every command that writes a folder goes through here.

A new folder is written into a temporary sibling and renamed onto its destination at the end. A
folder that already exists (empty, or non-empty with --force) is written *into*: the files are
staged in a hidden folder inside it and moved into place at the end, so the folder itself is never
renamed away. That is what makes a mount point, `.` or a folder another program holds open work.
Either way a crash, a refused input or Ctrl-C leaves the old contents (or nothing) and never a
half-written folder. A read-only destination is refused up front, never replaced.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import stat
import tempfile
from collections.abc import Iterator
from pathlib import Path

_STAGE_PREFIX = ".dogger-staging-"
_OLD_PREFIX = ".dogger-old-"


def _read_only(path: Path) -> bool:
    """No write permission for us, no write bit at all (root ignores permissions, but a folder
    chmod'ed read-only is the user saying no), or a read-only file system."""
    st = path.stat()
    if not os.access(path, os.W_OK | os.X_OK):
        return True
    if not st.st_mode & (stat.S_IWUSR | stat.S_IWGRP | stat.S_IWOTH):
        return True
    return bool(os.statvfs(path).f_flag & os.ST_RDONLY)


def check_output_dir(out: Path, force: bool) -> None:
    """Refuse a non-empty output without --force, a read-only output, or an output whose parent
    cannot be written."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise FileExistsError(f"{out} exists and is not a directory")
    if out.is_dir():
        if any(out.iterdir()) and not force:
            raise FileExistsError(f"{out} is not empty; pass --force to replace it")
        if _read_only(out):
            raise PermissionError(f"cannot write into {out}: the folder is read-only")
        return
    probe = out.resolve().parent
    while not probe.exists():
        probe = probe.parent
    if not probe.is_dir():
        raise NotADirectoryError(f"cannot create {out}: {probe} is a file, not a directory")
    if _read_only(probe):
        raise PermissionError(f"cannot write to {probe}: permission denied")


def replace_dir(src: Path, dst: Path) -> None:
    """Put the contents of `src` at `dst`: a new `dst` is `src` renamed; an existing `dst` keeps its
    inode and gets `src`'s entries moved in, its old entries moved aside first (put back if a move
    fails) and removed after."""
    src, dst = Path(src), Path(dst)
    dst.parent.mkdir(parents=True, exist_ok=True)
    if not dst.exists():
        os.rename(src, dst)
        return
    fill_dir(src, dst)


def fill_dir(src: Path, dst: Path) -> None:
    """Move `src`'s entries into the existing folder `dst`, replacing what was there; `src` is
    removed. Old entries go to a hidden folder in `dst` first and come back if a move fails."""
    old = Path(tempfile.mkdtemp(prefix=_OLD_PREFIX, dir=dst))
    keep = {old.name, src.name} if src.parent == dst else {old.name}
    moved_old, moved_new = [], []
    try:
        for entry in sorted(dst.iterdir()):
            if entry.name not in keep:
                os.rename(entry, old / entry.name)
                moved_old.append(entry.name)
        for entry in sorted(src.iterdir()):
            os.rename(entry, dst / entry.name)
            moved_new.append(entry.name)
    except OSError:
        for name in moved_new:
            os.rename(dst / name, src / name)
        for name in moved_old:
            os.rename(old / name, dst / name)
        shutil.rmtree(old, ignore_errors=True)
        raise
    shutil.rmtree(old, ignore_errors=True)
    shutil.rmtree(src, ignore_errors=True)


@contextlib.contextmanager
def staged_dir(out: Path) -> Iterator[Path]:
    """A temporary folder to write into: a sibling of a new `out` (renamed onto it when the block
    ends), or a hidden folder inside an existing `out` (its entries moved in when the block ends).
    Removed when the block raises. Check `out` first (`check_output_dir`) where a non-empty or
    read-only one must be refused."""
    out = Path(out).resolve()
    inside = out.is_dir()
    if not inside:
        out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=_STAGE_PREFIX if inside else f".{out.name}.tmp-",
                                dir=out if inside else out.parent))
    tmp.chmod(0o755)
    try:
        yield tmp
        if inside:
            fill_dir(tmp, out)
        else:
            replace_dir(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
