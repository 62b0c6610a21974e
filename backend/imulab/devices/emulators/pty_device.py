"""A device thread behind a pseudo-terminal: the driver opens `path`, the device owns the
other end."""

from __future__ import annotations

import contextlib
import os
import select
import threading
import tty


class PtyDevice:
    """Owns a pty pair and a thread; subclasses implement `_serve_once`."""

    POLL_S = 0.005

    def __init__(self, name: str) -> None:
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)  # bytes pass unchanged: no echo, no newline translation
        os.set_blocking(self._master, False)
        self.path = os.ttyname(self._slave)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"emulator-{name}", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            self._serve_once()

    def _serve_once(self) -> None:
        raise NotImplementedError

    def _read_available(self, timeout_s: float) -> bytes:
        ready, _, _ = select.select([self._master], [], [], timeout_s)
        if not ready:
            return b""
        try:
            return os.read(self._master, 4096)
        except (BlockingIOError, OSError):
            return b""

    def _write(self, data: bytes) -> bool:
        """Write what fits; False when the other end's buffer is full (an overrun)."""
        try:
            os.write(self._master, data)
            return True
        except (BlockingIOError, OSError):
            return False

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(2.0)
        for fd in (self._master, self._slave):
            with contextlib.suppress(OSError):
                os.close(fd)
