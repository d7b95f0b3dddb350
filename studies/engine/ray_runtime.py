"""Ray for the engine: start or join it, and run a kind's units as Ray tasks.

A unit's plain function becomes a Ray task with ``max_retries=0`` (a trial's seeds are
not trained twice behind the driver's back); a generator function becomes a streaming
generator task that yields the unit's reports and then :class:`Done` with its result
(see :mod:`studies.kind` for why streaming tasks rather than a reporter actor). A task
asks Ray for the unit's CPUs and, for a :class:`DeviceUnit`, its GPUs: Ray then runs it
only where they are free and points ``CUDA_VISIBLE_DEVICES`` at the ones it got.
"""

from __future__ import annotations

import contextlib
import logging
import os
from collections.abc import Callable, Generator
from dataclasses import dataclass
from typing import Any

from lander import numerics
from studies.errors import StudyError
from studies.kind import Unit
from studies.run_context import SOURCE_VAR


def ensure_ray(address: str | None) -> bool:
    """Start a local Ray, or join ``address`` (or RAY_ADDRESS); reuse one already running.

    A ``host:port`` address is probed first (:func:`probe_address`), so that an
    unreachable cluster, or a port that is no Ray head, is a one-line error in seconds
    rather than minutes of retries.
    Its workers compute at this process's arithmetic level (:mod:`lander.numerics`): a
    local Ray's inherit the variables, a joined cluster's get them in the job's runtime
    environment.
    Returns whether this call connected (False: a Ray was already initialised).
    """
    import ray

    if ray.is_initialized():
        return False
    address = address or os.environ.get("RAY_ADDRESS") or None
    if address in (None, "local"):
        kwargs: dict[str, Any] = {"address": "local", "_node_ip_address": "127.0.0.1"}
    else:
        probe_address(address)
        # A cluster started elsewhere: its workers get this process's arithmetic level
        # from the job's runtime environment (a local Ray's inherit it).
        env_vars = numerics.ray_env_vars()
        if SOURCE_VAR in os.environ:  # the runs' context tags (studies.run_context)
            env_vars[SOURCE_VAR] = os.environ[SOURCE_VAR]
        kwargs = {"address": address, "runtime_env": {"env_vars": env_vars}}
    try:
        context = ray.init(
            include_dashboard=False, log_to_driver=False, logging_level=logging.WARNING, **kwargs
        )
    except Exception as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise StudyError(f"cannot reach Ray at {address!r}: {first}") from None
    if kwargs["address"] == "local":  # a Ray we started: clean it up if we are killed
        session_dir = (getattr(context, "address_info", None) or {}).get("session_dir")
        if session_dir:
            from studies.ray_reaper import start_reaper

            start_reaper(os.getpid(), str(session_dir))
    return True


def probe_address(address: str | None) -> None:
    """A quick check of a ``host:port`` Ray address (None, ``local``, ``auto``: none): it
    must be reachable and answer as a Ray cluster does (:func:`studies.stores.probe_grpc`),
    so that a wrong address is a one-line error in seconds, not minutes of Ray's retries."""
    from studies.stores import probe_grpc, ray_host_port

    address = address or os.environ.get("RAY_ADDRESS") or None
    if address in (None, "local"):
        return
    assert address is not None
    where = ray_host_port(address)
    if where is not None:  # "auto" and other forms: let Ray resolve them
        probe_grpc(*where, "Ray at")


@dataclass(frozen=True, eq=False)
class DeviceUnit(Unit):
    """A unit whose task needs GPUs besides its CPUs (a population program on CUDA)."""

    num_gpus: float = 0.0


def num_gpus(unit: Unit) -> float:
    """The GPUs a unit's task asks Ray for."""
    return unit.num_gpus if isinstance(unit, DeviceUnit) else 0.0


def check_gpus(needed: float) -> None:
    """Refuse (one line) units that ask for more GPUs than the whole Ray cluster has: Ray
    would keep them waiting for ever."""
    import ray

    have = float(ray.cluster_resources().get("GPU", 0.0))
    if needed > have:
        raise StudyError(
            f"a task asks for {needed:g} GPU and the Ray cluster has {have:g}; allowed: a "
            "Ray with a GPU (start it on a machine with one), or [parallel] device = 'cpu'"
        )


@dataclass(frozen=True)
class Done:
    """The last item of a streaming unit's task: the value its generator returned."""

    value: Any


def _adopt(source: str | None) -> None:
    """Take the driver's run context (:mod:`studies.run_context`) into this worker: a
    worker of a Ray started before the command, or elsewhere, did not inherit it."""
    if source:
        os.environ[SOURCE_VAR] = source


def _call(source: str | None, fn: Callable[..., Any], *args: Any) -> Any:
    """Run a unit in its worker, under the driver's run context."""
    _adopt(source)
    return fn(*args)


def _stream(
    source: str | None, fn: Callable[..., Generator[Any, None, Any]], *args: Any
) -> Generator[Any, None, None]:
    """Run a streaming unit: its reports, then :class:`Done` with its return value."""
    _adopt(source)
    result = yield from fn(*args)
    yield Done(result)


class Launcher:
    """Submits units as Ray tasks (one remote function per shape, made once) and cancels
    them."""

    def __init__(self) -> None:
        self._remotes: dict[tuple[Any, float, bool, float, bool], Any] = {}

    def _remote(
        self,
        fn: Callable[..., Any],
        num_cpus: float,
        streaming: bool,
        paced: bool = False,
        gpus: float = 0.0,
    ) -> Any:
        import ray

        key = (fn, num_cpus, paced, gpus, streaming)
        if key not in self._remotes:
            name = getattr(fn, "__name__", "unit")  # Ray names the task after the unit
            options: dict[str, Any] = {"num_cpus": num_cpus, "max_retries": 0, "name": name}
            if gpus:
                options["num_gpus"] = gpus
            if streaming:
                options["num_returns"] = "streaming"
            if paced:  # the generator waits at a yield until the driver took the item
                options["_generator_backpressure_num_objects"] = 1
            self._remotes[key] = ray.remote(**options)(_stream if streaming else _call)
        return self._remotes[key]

    def submit(self, unit: Unit) -> Any:
        """Start ``unit``; returns its ObjectRef (an ObjectRefGenerator if it streams)."""
        source = os.environ.get(SOURCE_VAR)
        if unit.streaming:
            remote = self._remote(unit.fn, unit.num_cpus, True, unit.paced, num_gpus(unit))
            return remote.remote(source, unit.fn, *unit.args)
        remote = self._remote(unit.fn, unit.num_cpus, False, gpus=num_gpus(unit))
        return remote.remote(source, unit.fn, *unit.args)

    @staticmethod
    def cancel(ref: Any, force: bool) -> None:
        """Cancel a unit's task; ``force`` kills its worker (the driver is stopping)."""
        import ray

        # Already finished, or Ray is going away: nothing to cancel.
        with contextlib.suppress(Exception):
            ray.cancel(ref, force=force)


__all__ = [
    "DeviceUnit",
    "Done",
    "Launcher",
    "check_gpus",
    "ensure_ray",
    "num_gpus",
    "probe_address",
]
