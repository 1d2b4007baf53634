"""Process pools whose workers end with the process that made them.

A worker of a `concurrent.futures.ProcessPoolExecutor` waits for work in a pipe read, and a parent
killed by SIGKILL or SIGTERM (`timeout`, the out-of-memory killer) never tells it to stop: it
stayed, holding its memory, forever. Each worker of `pool` runs a thread that polls its parent
process id: once the parent is gone the worker is re-parented (the id changes) and ends itself.
"""

from __future__ import annotations

import concurrent.futures
import multiprocessing
import os
import threading
import time

POLL_S = 0.2  # [s] how often a worker looks for its parent


def pool(workers: int) -> concurrent.futures.ProcessPoolExecutor:
    """A pool of `workers` spawned processes, each ending within POLL_S of this process's end."""
    return concurrent.futures.ProcessPoolExecutor(
        workers, mp_context=multiprocessing.get_context("spawn"), initializer=watch_parent, initargs=(os.getpid(),))


def watch_parent(parent: int) -> None:
    """Start a daemon thread that ends this process once its parent is no longer `parent`."""
    threading.Thread(target=_exit_without, args=(parent,), name="slidebal-watch-parent", daemon=True).start()


def _exit_without(parent: int) -> None:
    while os.getppid() == parent:
        time.sleep(POLL_S)
    os._exit(1)  # no cleanup: the results it could send have no reader
