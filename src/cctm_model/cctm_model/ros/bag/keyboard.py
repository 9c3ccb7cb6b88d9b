"""Keyboard controls of ``cctm-bag play``: the terminal in cbreak mode, keys read by a thread.

``decode_keys`` is the pure part (bytes -> key names); :class:`KeyboardControls` puts the
terminal (stdin) in cbreak mode (keys arrive one by one, no echo, Ctrl-C still a signal)
only when stdin is the terminal this process is in the foreground of, and restores it on
exit whatever happened. It does nothing elsewhere (a pipe, a file, a background job, a
process without a controlling terminal such as a child of bringup or of the tests).
"""

from __future__ import annotations

import os
import select
import sys
import threading
from typing import Callable

__all__ = ["KEYS", "decode_keys", "KeyboardControls"]

#: key name -> bytes the terminal sends (ros2 bag's are SPACE and CURSOR_RIGHT; 's' is ours)
KEYS = {"pause": (b" ",), "step": (b"s", b"S", b"\x1b[C", b"\x1bOC")}


def decode_keys(data: bytes) -> list[str]:
    """The control keys in ``data`` in order ('pause', 'step'); other bytes are ignored."""
    out, i = [], 0
    while i < len(data):
        for name, seqs in KEYS.items():
            seq = next((s for s in seqs if data.startswith(s, i)), None)
            if seq is not None:
                out.append(name)
                i += len(seq)
                break
        else:
            i += 1
    return out


def _foreground_terminal(fd: int) -> bool:
    try:
        return os.isatty(fd) and os.tcgetpgrp(fd) == os.getpgrp()
    except OSError:  # a tty that is not our controlling terminal
        return False


class KeyboardControls:
    """Context manager: calls ``on_key(name)`` for each control key typed on stdin.

    ``active`` says whether the terminal is being read (see the module doc)."""

    def __init__(self, on_key: Callable[[str], None], *, enabled: bool = True, stream=None):
        self.on_key = on_key
        self.stream = stream if stream is not None else sys.stdin
        self.active = False
        self._saved = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        try:
            self._fd = self.stream.fileno()
        except (AttributeError, OSError, ValueError):
            self._fd = None
        self._enabled = enabled and self._fd is not None and _foreground_terminal(self._fd)

    def __enter__(self) -> "KeyboardControls":
        if not self._enabled:
            return self
        import termios
        import tty

        self._saved = termios.tcgetattr(self._fd)
        tty.setcbreak(self._fd)
        self.active = True
        self._thread = threading.Thread(target=self._read, name="keyboard", daemon=True)
        self._thread.start()
        return self

    def _read(self) -> None:
        while not self._stop.is_set():
            ready, _, _ = select.select([self._fd], [], [], 0.05)
            if not ready:
                continue
            try:
                data = os.read(self._fd, 64)
            except OSError:
                return
            if not data:  # end of input
                return
            for name in decode_keys(data):
                self.on_key(name)

    def __exit__(self, *exc) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(1.0)
        if self._saved is not None:
            import termios

            termios.tcsetattr(self._fd, termios.TCSADRAIN, self._saved)
            self._saved = None
        self.active = False
