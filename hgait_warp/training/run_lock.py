"""One writer per run folder: an advisory ``flock`` on the folder itself, held while a run writes it.
The kernel drops it when its process ends, however it ends (kill -9 included), so a lock is never
stale, and it leaves no file in the folder."""

from __future__ import annotations

import fcntl
import os
import warnings
from pathlib import Path


class RunFolderLocked(Exception):
    """Another process is writing the run folder."""


class RunLock:
    def __init__(self, run_dir: Path):
        self.path = Path(run_dir)
        self._fd: int | None = os.open(self.path, os.O_RDONLY | os.O_DIRECTORY)
        try:
            fcntl.flock(self._fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _holder(self._fd)
            self.release()
            raise RunFolderLocked(
                f"{run_dir}: another hgait process{f' (pid {holder})' if holder else ''} is writing this run "
                "folder; wait for it to finish or stop it (one writer per run folder)"
            ) from None
        except OSError as exc:  # a file system without flock (some network mounts): run, but say so
            self.release()
            warnings.warn(
                f"{run_dir}: cannot lock ({exc.strerror or exc}); a second writer is not kept out", stacklevel=2
            )

    def release(self) -> None:
        if self._fd is not None:
            os.close(self._fd)  # closing drops the flock
            self._fd = None


def _holder(fd: int) -> int | None:
    """The pid holding a flock on ``fd``'s inode, from Linux's /proc/locks (None elsewhere)."""
    st = os.fstat(fd)
    inode = f"{os.major(st.st_dev):02x}:{os.minor(st.st_dev):02x}:{st.st_ino}"
    try:
        with open("/proc/locks") as f:
            for line in f:
                parts = line.split()
                if "FLOCK" in parts and inode in parts:
                    pid = parts[parts.index(inode) - 1]
                    return int(pid) if pid.isdigit() else None
    except OSError:
        pass
    return None
