"""Plant name + backend -> a Simulator. The engine only ever gets simulators from here."""

from __future__ import annotations

import importlib

import jax

from slidebal.errors import InputError
from slidebal.simulator import Simulator

PLANTS = ("biped", "fake")
BACKENDS = ("jax", "cpu", "auto")


def resolve_backend(backend: str) -> str:
    """'auto' -> 'jax' on an accelerator, else 'cpu' (the MuJoCo C + Clarabel reference)."""
    if backend not in BACKENDS:
        raise InputError(f"backend {backend!r} is unknown; use one of {', '.join(BACKENDS)}")
    if backend == "auto":
        return "jax" if jax.default_backend() != "cpu" else "cpu"
    return backend


def get_simulator(plant: str, backend: str) -> Simulator:
    """The simulator of `plant` on `backend` ('auto' resolved first)."""
    backend = resolve_backend(backend)
    if plant == "fake":
        from slidebal.fake import FakeSimulator

        return FakeSimulator(backend)
    if plant == "biped":
        try:
            module = importlib.import_module("slidebal.sim.simulator")
        except ImportError as e:
            raise InputError(
                f"plant 'biped' is not available: slidebal.sim.simulator does not import ({e}); "
                "install slidebal completely, or use plant = \"fake\" to try the sweep engine"
            ) from None
        return module.BipedSimulator(backend)
    raise InputError(f"plant {plant!r} is unknown; use one of {', '.join(PLANTS)}")
