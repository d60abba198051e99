"""Shared fixtures; hypothesis runs derandomized so that the suite is deterministic."""

import os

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

#: The BLAS thread pools' variables (OpenBLAS, and the OpenMP and MKL builds' own).
BLAS_THREADS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def pytest_configure(config: pytest.Config) -> None:
    """Spread the cores over the xdist workers: each worker's BLAS gets cores // workers
    threads, so that workers × threads ≤ cores (two workers of two threads each on two cores
    queue for the cores: on two cores, warm, ``OPENBLAS_NUM_THREADS=2 pytest`` took 172 s and
    ``pytest`` 156 s).
    Set in the controller, before it starts the workers, which inherit the environment; left
    alone if the user set any of the variables, or with ``-n 0`` (one process: all cores)."""
    workers = getattr(config.option, "numprocesses", None)
    if hasattr(config, "workerinput") or not isinstance(workers, int) or workers < 2:
        return
    if any(name in os.environ for name in BLAS_THREADS):
        return
    threads = str(max(1, (os.cpu_count() or 1) // workers))
    for name in BLAS_THREADS:
        os.environ[name] = threads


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
