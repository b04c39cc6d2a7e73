"""The headless take-off question (runtime.operator.prompt_line): the answer's line, the end of
input, and an abort while it is open, which must end the question at once (Ctrl-C at the prompt
once left the process waiting for Enter); and the same through a real `flightapp fly` process."""

from __future__ import annotations

import asyncio
import contextlib
import io
import os
import pty
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from flightapp.runtime.operator import prompt_line

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture
def pipe() -> Iterator[tuple[int, int]]:
    r, w = os.pipe()
    yield r, w
    for fd in (r, w):
        with contextlib.suppress(OSError):  # the test closed it
            os.close(fd)


@pytest.mark.asyncio
async def test_the_answer_is_the_line_typed(pipe: tuple[int, int]) -> None:
    r, w = pipe
    out = io.StringIO()
    ask = asyncio.ensure_future(prompt_line("Type 'fly': ", asyncio.Event(), r, out))
    await asyncio.sleep(0.01)
    assert not ask.done()  # waiting for the operator, the loop free meanwhile
    os.write(w, b"fl")
    await asyncio.sleep(0.01)
    assert not ask.done()  # half a line is not an answer
    os.write(w, b"y\nmore")
    assert await asyncio.wait_for(ask, 2.0) == "fly"
    assert out.getvalue() == "Type 'fly': "


@pytest.mark.asyncio
async def test_the_end_of_input_is_an_empty_answer(pipe: tuple[int, int]) -> None:
    r, w = pipe
    os.close(w)
    assert await asyncio.wait_for(prompt_line("? ", asyncio.Event(), r, io.StringIO()), 2.0) == ""


@pytest.mark.asyncio
async def test_an_abort_ends_the_question_at_once(pipe: tuple[int, int]) -> None:
    r, _ = pipe
    stop = asyncio.Event()
    out = io.StringIO()
    ask = asyncio.ensure_future(prompt_line("? ", stop, r, out))
    await asyncio.sleep(0.01)
    stop.set()
    assert await asyncio.wait_for(ask, 1.0) is None
    assert out.getvalue() == "? \n"


@pytest.mark.asyncio
async def test_a_regular_file_is_read_at_once(tmp_path: Path) -> None:
    f = tmp_path / "answers"
    f.write_text("no\nfly\n")
    fd = os.open(f, os.O_RDONLY)
    try:
        answer = await prompt_line("? ", asyncio.Event(), fd, io.StringIO())
    finally:
        os.close(fd)
    assert answer == "no"


@pytest.mark.sitl
@pytest.mark.timeout(90)
def test_ctrl_c_at_the_take_off_prompt_exits_at_once(tmp_path: Path) -> None:
    """A headless SITL flight asks on its terminal; SIGINT (Ctrl-C) while it asks: the abort is
    logged and the process ends within seconds, nobody pressing Enter."""
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    # stdin a terminal (a pty), as the operator's: its read blocks until a line is typed
    master, slave = pty.openpty()
    proc = subprocess.Popen(
        [
            sys.executable, "-m", "flightapp.cli", "fly", "missions/hover.yaml", "--sim",
            "--no-tui", "--auto-ports", "--speed", "4", "--log-dir", str(tmp_path),
            "--set", "vehicles[0].link.backend=pymavlink",
        ],
        cwd=REPO, env=env, stdin=slave, stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )  # fmt: skip
    assert proc.stdout is not None
    try:
        seen = b""
        deadline = time.monotonic() + 60
        os.set_blocking(proc.stdout.fileno(), False)
        while b"Type 'fly'" not in seen:
            assert proc.poll() is None, proc.stderr.read() if proc.stderr else b""
            assert time.monotonic() < deadline, "no take-off question"
            seen += proc.stdout.read() or b""
            time.sleep(0.05)
        t_int = time.monotonic()
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=20)  # the terminal is left open: no Enter
        took = time.monotonic() - t_int
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        os.close(slave)
        os.close(master)
    assert proc.returncode == 1  # not completed
    assert took < 10.0
    text = err.decode()
    assert "fault: abort: operator abort (from signal SIGINT)" in text
