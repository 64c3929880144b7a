"""A node's stdout and stderr (its log file) that lose what a full disk cannot take instead of
raising: a node's log is worth less than its run. Without it a full disk killed nodes on
their next print (a router exited 1 at the run's end), and Python's exit-time flush turned
a finished node's status into 120."""

from __future__ import annotations

import io
import os
import sys


class LossyStream(io.TextIOBase):
    """Text written straight to ``fd`` (unbuffered: nothing is held to fail later); a write
    the file system refuses is dropped and counted in ``lost_bytes``."""

    def __init__(self, fd: int, name: str):
        self.fd, self.stream_name = fd, name
        self.lost_bytes = 0

    def write(self, text: str) -> int:
        data = text.encode("utf-8", errors="replace")
        try:
            while data:
                data = data[os.write(self.fd, data) :]
        except OSError:  # ENOSPC, EDQUOT, EIO, a closed pipe: the line is lost, not the node
            self.lost_bytes += len(data)
        return len(text)

    def writable(self) -> bool:
        return True

    def fileno(self) -> int:
        return self.fd

    def isatty(self) -> bool:
        return False

    @property
    def encoding(self) -> str:  # type: ignore[override]
        return "utf-8"


def lossy_logs() -> None:
    """sys.stdout and sys.stderr as LossyStreams on their descriptors (once per process)."""
    for name in ("stdout", "stderr"):
        stream = getattr(sys, name)
        if isinstance(stream, LossyStream) or stream is None:
            continue
        try:
            stream.flush()
        except (OSError, ValueError):  # a full disk already: what it held is lost, not the node
            pass
        try:
            fd = stream.fileno()
        except (OSError, ValueError, io.UnsupportedOperation):
            continue  # no descriptor (a test's capture): left as it is
        setattr(sys, name, LossyStream(fd, name))
