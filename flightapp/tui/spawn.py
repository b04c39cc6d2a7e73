"""`flightapp fly` with its dashboard: the flight runs in this process, the dashboard in a child
process (`flightapp monitor --operator --socket PATH`) that owns the terminal.

While the child runs, this process's stdout and stderr (file descriptors 1 and 2, so also what C
libraries print) go to the flight's text log instead of the terminal, so nothing scribbles over the
dashboard. When the child exits or crashes, they are given back to the terminal, progress is logged
on stderr again, and a message says how to abort and how to reattach: the flight goes on headless.
"""

from __future__ import annotations

import contextlib
import logging
import os
import subprocess
import sys
import threading
from pathlib import Path
from typing import Any


class DashboardProcess:
    def __init__(self, socket_path: Path, text_log: Path) -> None:
        self.socket_path = socket_path
        self.text_log = text_log
        self.proc: subprocess.Popen[bytes] | None = None
        self.flight_over = threading.Event()
        self._lock = threading.Lock()
        self._saved: tuple[int, int] | None = None
        self._watcher: threading.Thread | None = None
        self._tty_attrs: list[Any] | None = None

    def command(self) -> list[str]:
        return [
            sys.executable,
            "-m",
            "flightapp.cli",
            "monitor",
            "--operator",
            "--socket",
            str(self.socket_path),
        ]

    def start(self) -> None:
        """Spawn the dashboard on the terminal; raises OSError when it cannot be started."""
        sys.stdout.flush()
        sys.stderr.flush()
        with contextlib.suppress(ImportError, OSError):
            import termios

            self._tty_attrs = termios.tcgetattr(0) if os.isatty(0) else None
        out, err = os.dup(1), os.dup(2)
        try:
            self.proc = subprocess.Popen(self.command(), stdout=out, stderr=err, close_fds=True)
        except OSError:
            os.close(out)
            os.close(err)
            raise
        self._saved = (out, err)
        fd = os.open(self.text_log, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
        os.dup2(fd, 1)
        os.dup2(fd, 2)
        os.close(fd)
        self._watcher = threading.Thread(target=self._watch, name="dashboard-watch", daemon=True)
        self._watcher.start()

    def _restore(self) -> bool:
        with self._lock:
            if self._saved is None:
                return False
            with contextlib.suppress(ValueError, OSError):
                sys.stdout.flush()
                sys.stderr.flush()
            out, err = self._saved
            self._saved = None
            if self.proc is not None and self.proc.returncode not in (0, None):
                self._reset_terminal(out)
            os.dup2(out, 1)
            os.dup2(err, 2)
            os.close(out)
            os.close(err)
            return True

    def _reset_terminal(self, fd: int) -> None:
        """After a dashboard that died without cleaning up: cooked mode, main screen, cursor on,
        mouse reporting off."""
        with contextlib.suppress(ImportError, OSError):
            import termios

            if self._tty_attrs is not None:
                termios.tcsetattr(0, termios.TCSADRAIN, self._tty_attrs)
        with contextlib.suppress(OSError):
            os.write(fd, b"\x1b[?1000l\x1b[?1003l\x1b[?1006l\x1b[?1049l\x1b[?25h\r\n")

    def _watch(self) -> None:
        assert self.proc is not None
        code = self.proc.wait()
        if not self._restore() or self.flight_over.is_set():
            return
        how = "exited" if code == 0 else f"crashed (exit {code})"
        print(
            f"flightapp: the dashboard {how}; the flight goes on headless.\n"
            f"  abort: Ctrl-C here, or `flightapp abort --socket {self.socket_path}`\n"
            f"  reattach (also to confirm take-off): "
            f"`flightapp monitor --operator --socket {self.socket_path}`",
            file=sys.stderr,
            flush=True,
        )
        handler = logging.StreamHandler(sys.stderr)
        handler.setFormatter(logging.Formatter("%(message)s"))
        logging.getLogger().addHandler(handler)

    def finish(self, terminate: bool = False) -> int | None:
        """The flight is over: wait for the operator to close the dashboard (it shows the end), then
        give the terminal back; `terminate`: the flight never started, close the dashboard now.
        Returns the dashboard's exit code."""
        self.flight_over.set()
        code = None
        if self.proc is not None and terminate and self.proc.poll() is None:
            self.proc.terminate()
        if self.proc is not None:
            with contextlib.suppress(KeyboardInterrupt):
                code = self.proc.wait()
        if self._watcher is not None:
            self._watcher.join(timeout=5.0)
        self._restore()
        return code
