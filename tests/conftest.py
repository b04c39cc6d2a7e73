"""Shared fixtures: they build worlds (parameter sets, states), never mocks."""

from __future__ import annotations

import asyncio
import os
import shutil
import signal
import tempfile
from collections.abc import Callable

import numpy as np
import pytest

from flightapp.core.params import SystemParams, VehicleParams

_RUNTIME_DIR_KEY = pytest.StashKey[str]()


def pytest_configure(config: pytest.Config) -> None:
    """Each test process (each xdist worker too) gets its own XDG_RUNTIME_DIR: the control sockets
    of its flights are the only ones `flightapp monitor` / `abort` find there, whatever else runs
    on the machine, and no test leaves a socket in the user's real runtime directory; and its own
    range of ports for --auto-ports."""
    # The tests that stop a flightapp process with SIGINT play the operator's terminal. A suite
    # started from a script's background job has SIGINT ignored (POSIX), and an ignored signal
    # stays ignored in every child, whose Ctrl-C would then do nothing (a run started as
    # `bash .ci/run &` failed both such tests; plain pytest resets its own handler, xdist's
    # workers are not checked). A handler, unlike SIG_IGN, is reset to the default at exec, so the
    # processes the tests start get SIGINT as from a terminal.
    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    d = tempfile.mkdtemp(prefix="flightapp-tests-")
    config.stash[_RUNTIME_DIR_KEY] = d
    os.environ["XDG_RUNTIME_DIR"] = d
    # --auto-ports hands out a port, releases it and a peer binds it later: two xdist workers
    # could be handed the same one. Each worker takes its ports from its own slice of the run's
    # range instead: FLIGHTAPP_PORT_RANGE as the run was started with (another job on the machine
    # can be given a disjoint one), else 20000-31999 (below Linux's ephemeral range, where the
    # OS's own bind(0) picks). The first process to get here (xdist's controller, or the only one)
    # records the run's range for the workers, whose FLIGHTAPP_PORT_RANGE is then their slice.
    base = os.environ.setdefault(
        "FLIGHTAPP_TEST_PORT_RANGE", os.environ.get("FLIGHTAPP_PORT_RANGE", "20000-31999")
    )
    lo, hi = (int(x) for x in base.split("-"))
    worker = os.environ.get("PYTEST_XDIST_WORKER", "gw0")
    count = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))
    k = int(worker[2:]) if worker[2:].isdigit() else 0
    size = (hi - lo + 1) // max(1, count)
    os.environ["FLIGHTAPP_PORT_RANGE"] = f"{lo + k * size}-{lo + (k + 1) * size - 1}"


def pytest_unconfigure(config: pytest.Config) -> None:
    d = config.stash.get(_RUNTIME_DIR_KEY, None)
    if d is not None:
        shutil.rmtree(d, ignore_errors=True)


def paper_system() -> SystemParams:
    """Section VII: ASTEC-Neo 2.22 kg on 1.45 m (d1 = +1), Tarot FY680 3.53 kg on 1.2 m (d2 = -1);
    bar 1.48 kg, 2 m, two 0.6 kg plates at the tips (J = 2 * 0.6 * 1^2 + 0.28 * 2^2 / 12)."""
    m = 1.48
    J = 2 * 0.6 * 1.0**2 + (m - 1.2) * 2.0**2 / 12
    return SystemParams(
        m=m, J=J, vehicles=(VehicleParams(2.22, 1.45, 1.0), VehicleParams(3.53, 1.2, -1.0))
    )


def random_system(rng: np.random.Generator, symmetric_d: bool = True) -> SystemParams:
    """An asymmetric parameter set in a physically plausible range."""
    d = rng.uniform(0.3, 1.5)
    d2 = -d if symmetric_d else -rng.uniform(0.2, 1.5)
    return SystemParams(
        m=rng.uniform(0.3, 3.0),
        J=rng.uniform(0.05, 2.0),
        vehicles=(
            VehicleParams(rng.uniform(1.0, 5.0), rng.uniform(0.5, 2.5), d),
            VehicleParams(rng.uniform(1.0, 5.0), rng.uniform(0.5, 2.5), d2),
        ),
        g=9.80665,
    )


@pytest.fixture
def paper_params() -> SystemParams:
    return paper_system()


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20261212)


def pytest_asyncio_loop_factories(
    config: pytest.Config, item: pytest.Item
) -> dict[str, Callable[[], asyncio.AbstractEventLoop]] | None:
    """Tests marked `lockstep` run on lockstep virtual time (flightapp.sim.lockstep): host load then
    slows a test down instead of making it miss deadlines (a ScaledClock at 4x turned a stall of the
    shared 2-core CI machine into a failed climb). Others get the default loop."""
    if item.get_closest_marker("lockstep") is None:
        return {"default": asyncio.new_event_loop}  # None is rejected by pytest-asyncio 1.5
    from flightapp.sim.lockstep import LockstepEventLoop

    return {"lockstep": LockstepEventLoop}


def fifo_permitted() -> bool:
    """Whether this machine lets a process enter SCHED_FIFO (tried in a child, not in pytest)."""
    import subprocess
    import sys

    code = "import os; os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))"
    return subprocess.run([sys.executable, "-c", code], capture_output=True, timeout=30).returncode == 0
