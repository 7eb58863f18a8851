"""One writer per run folder: an advisory ``flock`` on ``RUN/.hgait.lock``, held while a run writes the
folder. The kernel drops it when its process ends, however it ends (kill -9 included), so a lock is
never stale; the file itself stays (removing it would let two processes lock two different files)."""

from __future__ import annotations

import fcntl
import os
from pathlib import Path

LOCK_NAME = ".hgait.lock"


class RunFolderLocked(Exception):
    """Another process is writing the run folder."""


class RunLock:
    def __init__(self, run_dir: Path):
        self.path = Path(run_dir) / LOCK_NAME
        self._file = open(self.path, "a+")  # noqa: SIM115 - held until release()
        try:
            fcntl.flock(self._file, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            self._file.seek(0)
            holder = self._file.read().strip() or "another process"
            self._file.close()
            raise RunFolderLocked(
                f"{run_dir}: another hgait process ({holder}) is writing this run folder; wait for it to "
                "finish or stop it (one writer per run folder)"
            ) from None
        self._file.seek(0)
        self._file.truncate()
        self._file.write(f"pid {os.getpid()}\n")
        self._file.flush()

    def release(self) -> None:
        if not self._file.closed:
            self._file.close()  # closing drops the flock
