"""One BLAS thread in the processes that run the control loop (gait_contract.threads)."""

from __future__ import annotations

import numpy as np
import pytest
from threadpoolctl import threadpool_limits

from gait_contract.threads import CONTROL_LOOP_BLAS_THREADS, blas_threads, limit_blas_threads
from gait_contract.timing import AWAIT_KEY
from gait_plant.plant_node import PlantNode
from tests.fake_context import Bus, FakeContext


@pytest.fixture
def two_blas_threads():
    """BLAS at two threads for the test (as OpenBLAS starts on a 2-core machine), restored."""
    assert np.ones(1).sum() == 1.0          # NumPy (and its BLAS) loaded
    with threadpool_limits(limits=2, user_api='blas'):
        if blas_threads() != 2:
            pytest.skip('this BLAS does not take a thread count')
        yield


def test_limit_sets_every_blas_to_one_thread(two_blas_threads):
    limit_blas_threads()
    assert blas_threads() == CONTROL_LOOP_BLAS_THREADS == 1
    limit_blas_threads()                    # idempotent
    assert blas_threads() == 1


def test_limit_never_raises_a_lower_limit(two_blas_threads):
    limit_blas_threads(4)
    assert blas_threads() == 2


def test_the_plant_node_limits_its_process(two_blas_threads):
    PlantNode(FakeContext(PlantNode, Bus(), {AWAIT_KEY: ''}))
    assert blas_threads() == 1
