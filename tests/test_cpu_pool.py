"""The cpu backend's process pool: kept from batch to batch, replaced after one of its workers dies,
the batch's unfinished episodes run again on the new pool."""

import concurrent.futures.process
import os
import signal
import threading
import time

import numpy as np
import pytest

from slidebal.sim import cell, rollout_cpu
from slidebal.simulator import Settings

pytestmark = pytest.mark.slow  # worker pools started, killed and started again: 28-82 s of CPU a test
SETTINGS = Settings(duration=0.01)


@pytest.fixture(scope="module")
def cells():
    c = cell.defaults(2)
    c["dx"][:] = [0.02, 0.05]
    return c


def _assert_equal(result, reference):
    for name, values in reference.items():
        np.testing.assert_array_equal(result[name], values, err_msg=name)


def test_the_pool_is_kept_between_batches_and_replaced_after_a_worker_dies(cells):
    first = rollout_cpu.rollout(cells, SETTINGS, workers=2)
    pool = rollout_cpu._pool(2)
    again = rollout_cpu.rollout(cells, SETTINGS, workers=2)
    assert rollout_cpu._pool(2) is pool
    with pytest.raises(concurrent.futures.process.BrokenProcessPool):
        pool.submit(os._exit, 1).result()  # a worker dies between batches
    after = rollout_cpu.rollout(cells, SETTINGS, workers=2)
    assert rollout_cpu._pool(2) is not pool
    serial = rollout_cpu.rollout(cells, SETTINGS, workers=1)
    for result in (first, again, after):
        _assert_equal(result, serial)


def test_a_worker_killed_during_a_batch_costs_no_episode(cells):
    """SIGKILL to a worker while the batch runs, as the kernel's out-of-memory killer sends."""
    settings = Settings(duration=2.0)  # a worker's lockstep group of 2 episodes: about 2 s, so the kill at 1 s lands in it
    batch = {k: np.tile(v, 2) for k, v in cells.items()}  # 4 episodes on 2 workers
    reference = rollout_cpu.rollout(batch, settings, workers=2)  # the workers are up and warm
    pool = rollout_cpu._pool(2)
    victim = next(iter(pool._processes))
    killer = threading.Timer(1.0, os.kill, (victim, signal.SIGKILL))
    killer.start()
    started = time.perf_counter()
    result = rollout_cpu.rollout(batch, settings, workers=2)
    killer.join()
    assert time.perf_counter() - started > 1.0, "the batch finished before the kill: lengthen it"
    assert rollout_cpu._pool(2) is not pool
    _assert_equal(result, reference)


def test_a_workers_later_episodes_compile_nothing(cells):
    """Every program an episode needs is compiled in its first: a program compiled again at each
    episode kept its memory mappings, and after a few hundred episodes a worker hit the 65530 a
    process may have (Linux)."""
    def mappings():
        with open(f"/proc/{os.getpid()}/maps") as f:
            return sum(1 for _ in f)

    one = {k: v[0].item() for k, v in cells.items()}
    rollout_cpu.episode_cpu(one, SETTINGS)
    before = mappings()
    for dx in (0.03, 0.04, 0.06):
        rollout_cpu.episode_cpu(one | {"dx": dx}, SETTINGS)
    assert mappings() - before < 20


def test_episodes_side_by_side_are_the_episodes_alone():
    """episodes_cpu's lanes are independent: a falling episode (it stops at its fall) beside a
    standing one, a moving and pushed one (its own start velocity and push) and the padding, each
    as run alone."""
    standing, falling = cell.scalars(dict(dx=0.0, dy=0.07)), cell.scalars(dict(dx=0.2, dy=0.06, controller=1))
    pushed = cell.scalars(dict(dy=0.03, vx=0.1, vy=-0.05, push_force=300.0, push_angle=60.0, push_time=0.05,
                               push_duration=0.02))
    settings = Settings(duration=0.2)
    together = rollout_cpu.episodes_cpu([standing, falling, pushed], settings)
    assert together[1][0]["fell"] and not together[0][0]["fell"]
    for (metrics, _), c in zip(together, [standing, falling, pushed]):
        alone, _ = rollout_cpu.episode_cpu(c, settings)
        for name in alone:
            np.testing.assert_allclose(metrics[name], alone[name], rtol=1e-9, atol=1e-12, err_msg=name)


def test_groups_split_a_batch_evenly_into_lockstep_calls():
    assert rollout_cpu.groups(list(range(6)), 2) == [[0, 1, 2], [3, 4, 5]]
    sizes = [len(g) for g in rollout_cpu.groups(list(range(9)), 2)]
    assert sizes == [rollout_cpu.LOCKSTEP, rollout_cpu.LOCKSTEP, 9 - 2 * rollout_cpu.LOCKSTEP]
