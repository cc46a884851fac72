"""One run over several processes (hosts) with `jax.distributed`: joining, feeding, writing, failing.

    python -m experiments.run env=hopper algo=arc_gail seeds=16 distributed=true            # Slurm etc.
    python -m experiments.run ... distributed=true coordinator=HOST:PORT num_processes=N process_id=I

Every process runs the same program (JAX's multi-controller model). After `join`, `jax.devices()`
lists the devices of every process; the seed-stacked TrainState becomes one global array per leaf,
sharded over all of them (`init_state`): seeds along the leading axis when their count is a
multiple of the global device count, else the vectorised envs (axis 1) with everything else
replicated, as `arc_jax.sharding.place_on_devices` does on one host. Each process computes and
transfers only its own part (`jax.make_array_from_process_local_data`). The compiled chunks are
unchanged: `jit(vmap(...))` partitions them over the global mesh; seed-sharded chunks need no
communication at all.

Host-side values the run loop reads (metrics, gradient-step counters) are gathered to every process
(`fetch`); evaluation runs each process's own seeds on its own devices and gathers the returns
(`evaluate`). Only process 0 writes files (`is_writer`); checkpoints go through orbax, whose
CheckpointManager saves and restores every process's shards together (`arc_jax.checkpoint`).

Failure: a process that dies closes its gloo/NCCL connections and stops its heartbeats. The others
fail at their next collective or, at the latest, when the coordinator misses `heartbeat_timeout_s`
seconds of heartbeats, and JAX ends them. An uncaught error in any process of a job ends that
process at once (`os._exit`), after one line naming the cause, instead of waiting at JAX's shutdown
barrier for processes that are themselves waiting for it.
"""

from __future__ import annotations

import os
import sys
import traceback
from dataclasses import dataclass

import numpy as np

SETTINGS = ("distributed", "coordinator", "num_processes", "process_id", "heartbeat_timeout_s", "init_timeout_s")
EXIT_ERROR, EXIT_PEER_LOST = 1, 4
# Substrings of the errors a collective or the coordination service raises when a peer is gone.
_PEER_LOST = ("Connection closed by peer", "Connection reset by peer", "heartbeat", "UNAVAILABLE", "Gloo",
              "coordination service", "NCCL")


class SettingError(ValueError):
    """Bad distributed settings (one line, exit code 2)."""


@dataclass(frozen=True)
class JobSettings:
    """How this process joins a job. None: JAX's auto-detection (Slurm, Open MPI, Kubernetes, Cloud TPU)."""

    distributed: bool = False
    coordinator: str | None = None  # HOST:PORT of process 0
    num_processes: int | None = None
    process_id: int | None = None
    heartbeat_timeout_s: int = 60  # a process silent this long is taken as dead and the job ends
    init_timeout_s: int = 300  # how long to wait for every process to join


def split_settings(argv: list[str]) -> tuple[list[str], JobSettings]:
    """Take this module's key=value settings out of `argv`; the rest is for experiments.run's compose."""
    rest, given = [], {}
    for arg in argv:
        key, sep, value = arg.partition("=")
        if sep and key.lstrip("+") in SETTINGS:
            given[key.lstrip("+")] = value
        else:
            rest.append(arg)
    values = {}
    for key, value in given.items():
        if key == "distributed":
            if value.lower() not in ("true", "false"):
                raise SettingError(f"setting 'distributed' must be true or false, got {value!r}")
            values[key] = value.lower() == "true"
        elif key == "coordinator":
            host, sep, port = value.rpartition(":")
            if not sep or not host or not port.isdigit():
                raise SettingError(f"setting 'coordinator' must be HOST:PORT (process 0's address), got {value!r}")
            values[key] = value
        else:
            try:
                number = int(value)
            except ValueError:
                raise SettingError(f"setting '{key}' must be an integer, got {value!r}") from None
            if number < (0 if key == "process_id" else 1):
                raise SettingError(f"setting '{key}' must be {'>= 0' if key == 'process_id' else '>= 1'}, got {number}")
            values[key] = number
    settings = JobSettings(**values)
    explicit = [k for k in ("coordinator", "num_processes", "process_id") if k in values]
    if explicit and not settings.distributed:
        raise SettingError(f"{', '.join(explicit)} given without distributed=true")
    known = set(explicit) | ({"coordinator"} if os.environ.get("JAX_COORDINATOR_ADDRESS") else set())
    if settings.distributed and known and len(known) < 3 and not _cluster_detected():
        missing = [k for k in ("coordinator", "num_processes", "process_id") if k not in known]
        raise SettingError(
            f"distributed=true outside a cluster JAX detects (Slurm, Open MPI, Kubernetes, Cloud TPU) needs "
            f"coordinator, num_processes and process_id; missing: {', '.join(missing)}"
        )
    if settings.process_id is not None and settings.num_processes is not None:
        if settings.process_id >= settings.num_processes:
            raise SettingError(
                f"process_id must be below num_processes ({settings.num_processes}), got {settings.process_id}"
            )
    return rest, settings


def _cluster_detected() -> bool:
    from jax._src import clusters

    return any(env.is_env_present() for env in clusters.ClusterEnv._cluster_types if not env.opt_in_only_method)


def join(settings: JobSettings) -> None:
    """Join the job `settings` describes (no-op unless distributed=true); call before any jax computation."""
    if not settings.distributed:
        return
    import jax

    if jax.distributed.is_initialized():
        return
    # CPU processes exchange data through gloo (JAX's default on Linux; named so a change of default
    # does not silently break CPU jobs). GPU jobs use NCCL, TPU jobs ICI/DCN, whatever this says.
    jax.config.update("jax_cpu_collectives_implementation", "gloo")
    if (settings.coordinator is None and settings.num_processes is None and not _cluster_detected()
            and not os.environ.get("JAX_COORDINATOR_ADDRESS")):
        raise SettingError(
            "distributed=true but no cluster was detected (Slurm, Open MPI, Kubernetes, Cloud TPU); "
            "give coordinator=HOST:PORT num_processes=N process_id=I"
        )
    jax.distributed.initialize(
        coordinator_address=settings.coordinator,
        num_processes=settings.num_processes,
        process_id=settings.process_id,
        initialization_timeout=settings.init_timeout_s,
        heartbeat_timeout_seconds=settings.heartbeat_timeout_s,
        shutdown_timeout_seconds=settings.heartbeat_timeout_s,
    )
    sys.excepthook = _exit_job_on_error


def join_from_argv(argv: list[str]) -> list[str]:
    """experiments.run's start-up hook: join the job the arguments describe, return the other arguments."""
    rest, settings = split_settings(argv)
    join(settings)
    return rest


def _exit_job_on_error(kind, error, tb) -> None:
    """sys.excepthook of a process in a job: one line naming the cause, the traceback, then exit now."""
    import jax

    text = f"{kind.__name__}: {error}"
    where = f"process {jax.process_index()} of {jax.process_count()}"
    traceback.print_exception(kind, error, tb)
    if any(marker in text for marker in _PEER_LOST):
        print(f"error: {where}: another process of the distributed job stopped or lost contact; "
              f"this process stops too ({text.splitlines()[0][:300]})", file=sys.stderr, flush=True)
        code = EXIT_PEER_LOST
    else:
        print(f"error: {where} stopped on an error ({text.splitlines()[0][:300]}); the other processes "
              "stop at their next collective", file=sys.stderr, flush=True)
        code = EXIT_ERROR
    sys.stdout.flush()
    os._exit(code)  # not JAX's shutdown barrier: the other processes may never reach it


# -- who does what --------------------------------------------------------------------------------------
def is_writer() -> bool:
    """True on the process that writes run.json, metrics, plots and results: process 0 (or the only one)."""
    import jax

    return jax.process_index() == 0


_barriers = [0]  # barriers passed so far: every process passes the same ones in the same order


def barrier(name: str, timeout_s: int = 300) -> None:
    """Wait until every process reaches `name` (no-op in one process); fails after `timeout_s`."""
    import jax
    from jax._src import distributed as jax_distributed

    if jax.process_count() > 1:
        _barriers[0] += 1  # a barrier's id is used once: the n-th barrier of the run is named apart
        jax_distributed.global_state.client.wait_at_barrier(f"arc_jax:{_barriers[0]}:{name}", timeout_s * 1000)


# -- the global state ------------------------------------------------------------------------------------
def global_devices() -> list:
    """Every process's devices, process 0's first: the order of the global mesh (so each process's
    seeds are one contiguous block)."""
    import jax

    return sorted(jax.devices(), key=lambda d: (d.process_index, d.id))


def _check_devices(devices) -> None:
    if devices not in (1, "1", "all", "ALL"):
        raise SettingError(
            f"distributed=true uses every device of every process; leave devices at 1 or give devices=all, "
            f"got devices={devices!r}"
        )


def init_state(trainer, seeds: list[int], devices=1, transforms: list[str] | None = None):
    """The initial TrainState of `seeds` for this run (transforms: each seed's reward transform in a
    group's trainer, `Trainer.init`).

    One process: `trainer.init(seeds, transforms)`, unchanged. Several: global arrays over `global_devices()`,
    this process initialising and transferring only its own seeds (or, with too few seeds, every
    seed's parameters and its own block of envs).
    """
    import jax

    if jax.process_count() == 1:
        return trainer.init(seeds, transforms)
    if transforms is not None and len(set(transforms)) > 1:
        raise SettingError("algorithms run together (experiments.suite) need one process; pass together=false")
    _check_devices(devices)
    from jax.sharding import Mesh, NamedSharding, PartitionSpec

    devs = global_devices()
    procs, me = jax.process_count(), jax.process_index()
    if len(seeds) % len(devs) == 0:
        per_process = len(seeds) // procs
        mine = seeds[me * per_process:(me + 1) * per_process]
        local = jax.device_get(trainer.init(mine, None if transforms is None else transforms[:len(mine)]))
        sharding = NamedSharding(Mesh(np.array(devs), ("seeds",)), PartitionSpec("seeds"))
        return jax.tree_util.tree_map(
            lambda x: jax.make_array_from_process_local_data(sharding, x, (len(seeds),) + x.shape[1:]), local
        )
    num_envs, rows = trainer.cfg.num_envs, trainer.cfg.num_envs + trainer.parts.eval_rows  # + evaluation's rows
    if num_envs % len(devs) or rows % len(devs):
        along = f" (with eval_along's {trainer.parts.eval_rows} evaluation rows: {rows})" if rows != num_envs else ""
        raise SettingError(
            f"{len(seeds)} seed(s) and {num_envs} envs{along} cannot be split evenly over the job's {len(devs)} "
            f"devices ({procs} processes); use a multiple of {len(devs)} for seeds or for num_envs (and eval_episodes)"
        )
    mesh = Mesh(np.array(devs), ("envs",))
    replicated = NamedSharding(mesh, PartitionSpec())
    by_env = NamedSharding(mesh, PartitionSpec(None, "envs"))
    local = jax.device_get(trainer.init(seeds, transforms))
    env_part = {"env_state", "episode_step", "episode_return"}

    def place(x, sharded: bool):
        if not sharded:
            return jax.make_array_from_process_local_data(replicated, x, x.shape)
        block = x.shape[1] // procs  # num_envs, or num_envs + the evaluation's rows (env_state)
        return jax.make_array_from_process_local_data(by_env, x[:, me * block:(me + 1) * block], x.shape)

    fields = {}
    for name in local.__dataclass_fields__:
        value = getattr(local, name)
        fields[name] = jax.tree_util.tree_map(lambda x, s=name in env_part: place(x, s), value)
    return local.replace(**fields)


def _local_view(x):
    """The part of a global array this process holds, as an array over this process's devices only."""
    import jax
    from jax.sharding import Mesh, NamedSharding

    if not isinstance(x, jax.Array) or x.is_fully_addressable:
        return x
    sharding = x.sharding
    me, procs = jax.process_index(), jax.process_count()
    local_devices = [d for d in sharding.mesh.devices.flat if d.process_index == me]
    mesh = Mesh(np.array(local_devices), sharding.mesh.axis_names)
    shape = list(x.shape)
    for dim, axis in enumerate(sharding.spec):
        if axis is not None:
            shape[dim] //= procs
    by_device = {s.device: s.data for s in x.addressable_shards}
    return jax.make_array_from_single_device_arrays(
        tuple(shape), NamedSharding(mesh, sharding.spec), [by_device[d] for d in local_devices]
    )


def _seeds_sharded(tree) -> bool:
    """Whether the leading (seed) axis of `tree`'s arrays is split over the job's devices."""
    import jax

    for leaf in jax.tree_util.tree_leaves(tree):
        spec = getattr(getattr(leaf, "sharding", None), "spec", None)
        if getattr(leaf, "ndim", 0) >= 1 and spec is not None:
            return len(spec) > 0 and spec[0] is not None
    return False


def fetch(tree):
    """`jax.device_get`, for global arrays too: every process gets the whole value (a collective)."""
    import jax

    if jax.process_count() == 1:
        return jax.device_get(tree)
    from jax.experimental import multihost_utils

    return multihost_utils.process_allgather(tree, tiled=True)


def evaluate(trainer, state, key) -> dict[str, np.ndarray]:
    """`trainer.evaluate` over every seed of the job.

    Several processes: each evaluates the seeds it holds on its own devices; the results of
    seed-sharded states are gathered in seed order (with the envs split, every process holds every
    seed's policy and computes the same evaluation).
    """
    import jax

    if jax.process_count() == 1:
        return trainer.evaluate(state, key)
    local = trainer.evaluate(jax.tree_util.tree_map(_local_view, state), key)
    if not _seeds_sharded(state.agent):
        return local
    from jax.experimental import multihost_utils

    return jax.tree_util.tree_map(np.asarray, multihost_utils.process_allgather(local, tiled=True))


def any_process(flag: bool) -> bool:
    """True on every process when `flag` is true on any (a collective): for host-side decisions such
    as a time budget, which each process's clock would otherwise make on its own."""
    import jax

    if jax.process_count() == 1:
        return bool(flag)
    from jax.experimental import multihost_utils

    return bool(np.any(multihost_utils.process_allgather(np.asarray([flag]), tiled=True)))
