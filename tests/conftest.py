"""Shared fixtures: the paper's components, built once per test session."""

from __future__ import annotations

import signal
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))

# A shell without job control starts background jobs with SIGINT ignored, and Python then
# leaves it so: the tests of Ctrl-C (and their subprocesses) need the usual handler.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

from eltrack import circle_reference, load_scenario, ranb_controller, usv_plant  # noqa: E402
from eltrack.nn.rbf import RBFNetwork  # noqa: E402

BOX_LO = [-10.0, -10.0, -10.0, -2.0, -2.0, -2.0]
BOX_HI = [10.0, 10.0, 10.0, 2.0, 2.0, 2.0]
# The two-coordinate network of examples/user_plant.py and the arm2 scenario: Q = 50 nodes over
# the positions and rates their references visit. Q is fixed at compile time, so every n = 2
# test under the paper's law shares one compiled loop per plant kind by using this network.
ARM_LO = [-0.5, -0.5, -1.0, -1.0]
ARM_HI = [1.5, 1.5, 1.0, 1.0]


# The files in the order the workers take them (`--dist loadfile --no-loadscope-reorder`):
# the longest first, as measured on a fresh clone (docs/performance.md), so that no long file
# is left to run alone at the end while the other worker idles. xdist's own order, by the
# number of tests, put the campaign files (few tests, Dask clusters, most of a minute each)
# last. The files not named follow in their usual order.
LONGEST_FIRST = (
    "test_campaign_resume.py",
    "test_cli.py",
    "test_el_plants.py",
    "test_campaign_run.py",
    "test_usv_hand.py",
    "test_baselines.py",
    "test_closed_loop.py",
    "test_references_user.py",
    "test_results_accessor.py",
    "test_environment.py",
    "test_plots.py",
    "test_readme.py",
    "test_urdf.py",
    "test_registry.py",
    "test_package.py",
    "test_compare.py",
    "test_campaign_spec.py",
    "test_realtime.py",
    "test_digital.py",
    "test_batch.py",
    "test_sensors.py",
)


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    rank = {name: i for i, name in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))


@pytest.fixture(scope="session")
def network() -> RBFNetwork:
    return RBFNetwork.uniform_box(50, BOX_LO, BOX_HI, 3.0, 0)


@pytest.fixture(scope="session")
def arm_network() -> RBFNetwork:
    return RBFNetwork.uniform_box(50, ARM_LO, ARM_HI, 2.0, 0)


@pytest.fixture(scope="session")
def plant():
    return usv_plant()


@pytest.fixture(scope="session")
def reference():
    return circle_reference()


@pytest.fixture(scope="session")
def controller(plant, network):
    return ranb_controller(3, network, C2_hat_init=plant.nominal_inverse_inertia)


@pytest.fixture(scope="session")
def paper_scenario():
    return load_scenario("paper_usv")


@pytest.fixture()
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)
