"""Shared fixtures: the paper's reference orbit and controller parameters."""

from __future__ import annotations

import numpy as np
import pytest

from agents.params import MpcParams
from messages.blas import one_blas_thread
from plant.orbit import ReferenceOrbit

# The tests' own simulations (tests/sim_network.py) run BLAS as every ringmpc process does
one_blas_thread()


@pytest.fixture(scope="session")
def ref() -> ReferenceOrbit:
    return ReferenceOrbit()


@pytest.fixture(scope="session")
def params(ref) -> MpcParams:
    return MpcParams(radius_m=ref.radius_m, mean_motion_rad_s=ref.mean_motion_rad_s)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20261213)
