"""Running batches on a Ray cluster (`slidebal sweep ... --ray ADDRESS`), for more than one machine.

Each batch is one Ray task: the worker builds the simulator once (cached per worker process) and
runs the batch over its own local devices, padding to their count. Results are yielded as tasks
finish, so the engine stores every batch at once; at most `window` tasks are in flight.
ADDRESS is what ray.init takes ("auto", "ray://head:10001", ...), or "local" for a Ray runtime on
this machine. If Ray is already initialised in this process, that runtime is used.
"""

from __future__ import annotations

import functools
from typing import Iterable, Iterator

import numpy as np

from slidebal.errors import InputError
from slidebal.grid import Batch
from slidebal.simulator import Settings, Simulator


def require_ray():
    """The ray module, or an InputError saying how to install it."""
    try:
        import ray
    except ImportError:
        raise InputError("--ray needs Ray, which is not installed; pip install 'slidebal[ray]'") from None
    return ray


@functools.cache
def _simulator(plant: str, backend: str) -> Simulator:
    from slidebal.plants import get_simulator

    return get_simulator(plant, backend)


def _run_remote(plant: str, backend: str, settings: Settings, arrays: dict[str, np.ndarray]):
    """On a worker: (metrics of the batch, the backend that ran it)."""
    from slidebal.plants import resolve_backend
    from slidebal.engine import run_batch

    return run_batch(_simulator(plant, backend), arrays, settings), resolve_backend(backend)


def run_on_ray(
    address: str, plant: str, backend: str, settings: Settings, batches: Iterable[Batch]
) -> Iterator[tuple[Batch, dict[str, np.ndarray], str]]:
    """Connect now (so a bad address fails before anything is written), then run batches as Ray
    tasks as the result is iterated; `backend` may be 'auto' (each worker resolves it)."""
    ray = require_ray()
    if not ray.is_initialized():
        try:
            ray.init(address=None if address == "local" else address)
        except ConnectionError as e:
            raise InputError(
                f"--ray {address}: cannot connect ({e}); start a cluster with `ray start --head` "
                "and pass its address, or use --ray local"
            ) from None
    return _results(ray, plant, backend, settings, batches)


def _results(ray, plant: str, backend: str, settings: Settings, batches: Iterable[Batch]):
    """(batch, metrics, backend that ran it) as tasks finish; at most `window` tasks in flight."""
    gpus = ray.cluster_resources().get("GPU", 0)
    task = ray.remote(num_gpus=1 if gpus else 0, num_cpus=0 if gpus else 1)(_run_remote)
    window = 2 * int(gpus or ray.cluster_resources().get("CPU", 1))
    pending: dict = {}  # ray.ObjectRef -> Batch

    def finished():
        done, _ = ray.wait(list(pending), num_returns=1)
        metrics, ran_on = ray.get(done[0])
        return pending.pop(done[0]), metrics, ran_on

    for batch in batches:
        if len(pending) >= window:
            yield finished()
        pending[task.remote(plant, backend, settings, batch.arrays)] = batch
    while pending:
        yield finished()
