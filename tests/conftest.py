from __future__ import annotations

import numpy as np
import pytest

from mrptree.scenario import load_scenario


@pytest.fixture(scope="session")
def sar1():
    return load_scenario("sar_1uav_4ugv")


@pytest.fixture(scope="session")
def sar1_quiet():
    """The bundled 1 UAV + 4 UGV scenario without noise or wind."""
    return load_scenario("sar_1uav_4ugv", noise={"profile": "none"})


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
