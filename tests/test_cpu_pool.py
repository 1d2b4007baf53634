"""The cpu backend's process pool: kept from batch to batch, replaced after one of its workers dies."""

import concurrent.futures.process
import os

import numpy as np
import pytest

from slidebal.sim import cell, rollout_cpu
from slidebal.simulator import Settings

SETTINGS = Settings(duration=0.01)


def test_the_pool_is_kept_between_batches_and_replaced_after_a_worker_dies():
    cells = cell.defaults(2)
    cells["dx"][:] = [0.02, 0.05]
    first = rollout_cpu.rollout(cells, SETTINGS, workers=2)
    pool = rollout_cpu._pool(2)
    again = rollout_cpu.rollout(cells, SETTINGS, workers=2)
    assert rollout_cpu._pool(2) is pool
    with pytest.raises(concurrent.futures.process.BrokenProcessPool):
        pool.submit(os._exit, 1).result()  # a worker dies, as one killed for memory would
    with pytest.raises(concurrent.futures.process.BrokenProcessPool):
        rollout_cpu.rollout(cells, SETTINGS, workers=2)
    after = rollout_cpu.rollout(cells, SETTINGS, workers=2)
    assert rollout_cpu._pool(2) is not pool
    serial = rollout_cpu.rollout(cells, SETTINGS, workers=1)
    for name, values in serial.items():
        for result in (first, again, after):
            np.testing.assert_array_equal(result[name], values, err_msg=name)
