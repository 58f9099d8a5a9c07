"""Test-wide settings: hypothesis examples are not timed (a shared 2-CPU runner stalls at
random; a property test checks values, and speed is measured in benchmarks). Zenoh
sessions of the tests and of the processes they start use the loopback-only default
(multicast scouting off, tcp/127.0.0.1 endpoints): a developer's ZENOH_CONFIG is dropped.
Test workers (pytest-xdist) pick free ports apart."""
import os

import pytest
from hypothesis import settings

from bridge.link import transport
from bridge.telemetry.session import CONFIG_ENV
from tests.runs import MsvHilRuns

os.environ.pop(CONFIG_ENV, None)


def _worker_share_of_the_ports() -> None:
    """Under pytest-xdist (the README's `-n 2`) each worker, and every process it starts, picks
    free ports from its own slice of the range (MSV_HIL_PORTS): two workers never pick the one
    port between a pick and its child's bind. A range the developer set is split the same way."""
    worker, count = os.environ.get("PYTEST_XDIST_WORKER"), os.environ.get("PYTEST_XDIST_WORKER_COUNT")
    span = transport.pick_range()
    if not worker or not count or span is None:
        return
    index, count = int(worker.removeprefix("gw")), int(count)
    width = (span[1] - span[0]) // count
    low = span[0] + index * width
    os.environ[transport.PORTS_ENV] = f"{low}-{low + width - 1}"


_worker_share_of_the_ports()

settings.register_profile("msv-hil", deadline=None)
settings.load_profile("msv-hil")


@pytest.fixture(scope="session", autouse=True)
def compiled_kernels():
    """Compile the autopilot core's kernels (autopilot.jit) once, before any test starts a
    process: every process then loads them from numba's cache instead of compiling them
    (about 15 s on a fresh clone, which a process waiting to go live must not spend)."""
    from autopilot.node import warm_up
    from autopilot.variants import VARIANTS
    from bridge.campaign.engine import simulate
    from bridge.scenario import load

    sc = load("paper")
    for variant in VARIANTS:
        warm_up(sc, variant)
    short = sc.with_duration(0.1, settle_time=0.05)
    for variant in ("paper", "los-pid"):  # the batch engine's loop with each controller form
        simulate([short, short], variant)


@pytest.fixture(scope="session")
def msv_hil_runs(tmp_path_factory):
    """Completed msv-hil runs, one per meaning of its arguments, for tests that only read them
    (tests/runs.py): a docs page's command and a test that runs the same share the run."""
    return MsvHilRuns(tmp_path_factory)
