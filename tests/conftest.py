"""Shared fixtures; hypothesis runs derandomized so that the suite is deterministic."""

import numpy as np
import pytest
from hypothesis import HealthCheck, settings

import formfly

settings.register_profile(
    "formfly",
    derandomize=True,
    deadline=None,
    max_examples=60,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.load_profile("formfly")


@pytest.fixture(scope="session")
def paper() -> formfly.Scenario:
    """The shipped paper scenario (Wu et al. 2010, §4 and Table 1)."""
    return formfly.load_scenario("wu2010")


@pytest.fixture(scope="session")
def paper_formation(paper) -> formfly.Formation:
    return formfly.Formation.from_scenario(paper)


@pytest.fixture(scope="session")
def eccentric_formation(paper) -> formfly.Formation:
    """A chief with e = 0.1 (perigee 750 km altitude) and a nearby target orbit."""
    scn = paper.with_overrides(
        {
            "chief.a_km": 7850.0,
            "chief.e": 0.1,
            "target.a_km": 7850.0,
            "target.e": 0.10002,
            "chief.mean_anomaly_deg": 20.0,
            "target.mean_anomaly_deg": 20.0,
        }
    )
    return formfly.Formation.from_scenario(scn)


def rng(seed: int = 0) -> np.random.Generator:
    return np.random.default_rng(seed)
