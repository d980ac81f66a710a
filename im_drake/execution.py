"""Where the parallel work runs: in this process, on a local process pool, or on a Dask cluster.

Every parallel piece of im_drake (the table experiment's run chunks, Drake learning runs, Monte
Carlo batches) is a list of independent *units*: ``function(*arguments)`` returning a
:data:`Record` (a dict of numpy arrays, i.e. data that a checkpoint can hold without pickle).
:meth:`Backend.map` runs them and hands the records back in unit order, so the numbers never
depend on the backend or on the number of workers: every unit draws from its own generator
(:func:`generator`), seeded by the caller with a child of the seed (:func:`spawn_seeds`).
:func:`~im_drake.checkpoint.run_units` adds checkpoints and the Ctrl-C message on top.

- ``Backend()`` runs the units one after the other in this process;
- ``Backend(workers=N)`` on N local worker processes (a :class:`multiprocessing.pool.Pool`, fork
  where available);
- ``Backend(cluster=N)`` on a :class:`distributed.LocalCluster` of N worker processes, started for
  the call and closed after it;
- ``Backend(scheduler="tcp://host:8786")`` on an existing Dask cluster (``dask scheduler`` and
  ``dask worker ADDRESS`` on other hosts). :data:`SCHEDULER_VARIABLE` gives the address when no
  backend is chosen explicitly.

Expensive per-process objects (Drake diagrams) are built by :func:`resource` once per worker
process (and thread) and re-used by every unit that process runs, on the pool and on Dask alike.
An error while building one (a bad machine, a missing package) is the unit's error: it stops the
whole call with that error, on every backend. The optional ``distributed`` package (extra
``dask``) is imported only for the Dask backends; this module never imports Drake.
"""

from __future__ import annotations

import multiprocessing
import os
import pickle
import shutil
import signal
import sys
import tempfile
import threading
from collections import OrderedDict
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

Record = dict[str, np.ndarray]
"""What a unit hands back: named numpy arrays (strings as 0-d unicode arrays)."""

Unit = tuple[Callable[..., Record], tuple]
"""A unit of work: a module-level function and its (picklable) arguments."""

SCHEDULER_VARIABLE = "IM_DRAKE_SCHEDULER"
"""Environment variable: the address of a Dask scheduler to use when no backend is given."""

T = TypeVar("T")

HANDOVER_PREFIX = "handover-"
"""Prefix of the pool's hand-over folders inside the folder :func:`handover_folder` gives."""

_handover_root: Path | None = None


class ExecutionError(Exception):
    """The execution engine cannot run (no scheduler reachable, ``distributed`` missing, a bad
    ``--cluster`` value); the message is one line naming the fix."""


class Terminated(KeyboardInterrupt):
    """Raised in the main process by the SIGTERM handler of :func:`stop_on_sigterm`."""


class Interrupted(Exception):
    """A call stopped by Ctrl-C or SIGTERM; the message says what was kept and how to resume."""


@contextmanager
def stop_on_sigterm() -> Iterator[None]:
    """Within the block, SIGTERM raises :class:`Terminated` (a ``KeyboardInterrupt``) in the main
    thread, so that it unwinds like Ctrl-C: temporary files removed, workers stopped."""

    def handler(signum: int, frame: object) -> None:
        raise Terminated()

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


@contextmanager
def handover_folder(folder: Path) -> Iterator[None]:
    """Within the block, the local pool's hand-over folders (:meth:`Backend._pool`) go into
    ``folder`` (created when needed; the command's ``--out/.checkpoint``) instead of the system's
    temporary folder, where a killed command would leave them; the next command on that
    ``--out`` clears what a killed one left there."""
    global _handover_root
    previous = _handover_root
    _handover_root = Path(folder)
    try:
        yield
    finally:
        _handover_root = previous


# -- seeds ----------------------------------------------------------------------------------------


def spawn_seeds(seed: int | np.random.SeedSequence, count: int) -> list[np.random.SeedSequence]:
    """``count`` independent seeds, children of ``seed``: one per unit (or per part of a unit).

    Unit ``i`` always gets child ``i``, whatever the backend and the number of workers, so its
    numbers never depend on where it runs.
    """
    root = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
    return root.spawn(count)


def generator(seed: np.random.SeedSequence) -> np.random.Generator:
    """The generator a unit draws from: PCG64 seeded with ``seed`` (one of :func:`spawn_seeds`)."""
    return np.random.Generator(np.random.PCG64(seed))


# -- per-process resources -----------------------------------------------------------------------

_RESOURCES: OrderedDict[tuple[int, bytes, int], tuple[Callable, Any]] = OrderedDict()
_RESOURCES_KEPT = 4


def resource(factory: Callable[..., T], *arguments: Any) -> T:
    """``factory(*arguments)``, built once per process and thread and re-used afterwards.

    The key is the factory object and the pickle of its arguments, so a long-lived Dask worker
    serving several commands keeps a few different resources (the last ``_RESOURCES_KEPT``) side
    by side. Each thread gets its own: Drake contexts are not shared.
    """
    key = (id(factory), pickle.dumps(arguments), threading.get_ident())
    if key in _RESOURCES:
        _RESOURCES.move_to_end(key)
        return _RESOURCES[key][1]
    value = factory(*arguments)
    _RESOURCES[key] = (factory, value)  # the factory kept alive: its id stays its own
    while len(_RESOURCES) > _RESOURCES_KEPT:
        _RESOURCES.popitem(last=False)
    return value


# -- progress ticks -------------------------------------------------------------------------------

_tick_target: Callable[[int], object] | None = None


def tick(count: int = 1) -> None:
    """Report ``count`` steps of progress from inside a unit: to the progress bar in a serial
    call, through a queue from a pool worker; ignored on Dask (its units count when they end)."""
    if _tick_target is not None:
        _tick_target(count)


def _initialise_pool_worker(ticks: Any) -> None:
    """Pool worker start-up, which cannot fail: Ctrl-C and SIGTERM are the parent's business (the
    parent stops its workers), the worker dies with its parent, ticks go to the queue."""
    global _tick_target
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    _die_with_parent()
    _tick_target = ticks.put


def _die_with_parent() -> None:
    """On Linux, have the kernel kill this process when its parent dies (a SIGKILLed command
    leaves no worker running on)."""
    if sys.platform.startswith("linux"):
        import ctypes

        try:
            ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
        except OSError:
            return


# -- backends --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Backend:
    """Where units run. ``workers`` local processes (1: this process), or a local Dask cluster
    of ``cluster`` worker processes, or the Dask cluster whose scheduler is at ``scheduler``."""

    workers: int = 1
    cluster: int | None = None
    scheduler: str | None = None

    def __post_init__(self) -> None:
        if self.workers < 1:
            raise ExecutionError(f"the number of workers must be >= 1, got {self.workers}")
        if self.cluster is not None and self.cluster < 1:
            raise ExecutionError(f"--cluster local:N needs N >= 1, got {self.cluster}")
        if self.cluster is not None and self.scheduler is not None:
            raise ExecutionError("give either --cluster or --scheduler, not both")

    @classmethod
    def choose(
        cls, workers: int = 1, cluster: str | None = None, scheduler: str | None = None
    ) -> Backend:
        """The backend of the command-line options: ``--cluster local[:N]`` (N defaults to
        ``workers``), else ``--scheduler ADDRESS``, else :data:`SCHEDULER_VARIABLE`, else the
        pool of ``workers`` processes."""
        if cluster is not None:
            return cls(workers=workers, cluster=parse_cluster(cluster, workers))
        address = scheduler or os.environ.get(SCHEDULER_VARIABLE) or None
        return cls(workers=workers, scheduler=address)

    @property
    def is_dask(self) -> bool:
        return self.cluster is not None or self.scheduler is not None

    def check(self) -> None:
        """Before any work: connect to the scheduler once (an :class:`ExecutionError` when it
        cannot be reached within :func:`connect_timeout`); nothing to check otherwise."""
        if self.scheduler is not None:
            with _dask_client(self, _import_distributed()):
                pass

    def map(
        self,
        units: Sequence[Unit],
        *,
        weights: Sequence[int] | None = None,
        done: Callable[[int, Record], None] | None = None,
        skip: Mapping[int, Record] | None = None,
        bar: Any = None,
        name: str = "unit",
    ) -> list[Record]:
        """Run every unit not in ``skip`` and return all records in unit order.

        ``done(index, record)`` is called in this process as each unit finishes (a checkpoint
        saves it there). ``bar`` (a tqdm) advances by ``weights[i]`` per unit (default 1): from
        the units' :func:`tick` calls on this process and the pool, at each unit's end on Dask
        and for the skipped ones. Ctrl-C or SIGTERM stop the workers; the ``KeyboardInterrupt``
        propagates.
        """
        weights = list(weights) if weights is not None else [1] * len(units)
        records: dict[int, Record] = dict(skip or {})
        for index in records:
            _advance(bar, weights[index])
        pending = [i for i in range(len(units)) if i not in records]
        if pending:
            if self.is_dask:
                run = self._dask
            elif self.workers == 1 or len(pending) == 1:
                run = _serial
            else:
                run = self._pool
            for index, record in run(units, pending, weights, bar, name):
                records[index] = record
                if done is not None:
                    done(index, record)
        return [records[i] for i in range(len(units))]

    def _pool(
        self, units: Sequence[Unit], pending: list[int], weights: list[int], bar: Any, name: str
    ) -> Iterator[tuple[int, Record]]:
        context = multiprocessing.get_context("fork" if os.name == "posix" else "spawn")
        ticks = context.SimpleQueue()
        # The workers hand their records over in files and send only the file's name: a worker
        # never holds the result pipe's lock for long, so that stopping the pool on an interrupt
        # cannot wait forever behind a worker blocked writing a large record to a pipe nobody
        # reads any more.
        root = _handover_root
        if root is not None:
            root.mkdir(parents=True, exist_ok=True)
        handover = tempfile.mkdtemp(
            prefix=HANDOVER_PREFIX if root is not None else "im-drake-units-", dir=root
        )
        pool = context.Pool(min(self.workers, len(pending)), _initialise_pool_worker, (ticks,))
        clean = False
        try:
            workers = _pool_processes(pool)
            remaining = {i: pool.apply_async(_call_to_file, (handover, *units[i])) for i in pending}
            while remaining:
                remaining[min(remaining)].wait(timeout=0.1)
                _drain(ticks, bar)
                for index in sorted(i for i, result in remaining.items() if result.ready()):
                    yield index, _collect(remaining.pop(index).get())
                if _pool_processes(pool) != workers:
                    raise ExecutionError(
                        "a worker process died (killed, or out of memory) and took its unit "
                        "with it: run the command again (a checkpoint resumes it)"
                    )
            _drain(ticks, bar)
            clean = True
        finally:
            if clean:
                pool.close()
            else:  # an error or an interrupt: stop at once, the running units are lost
                pool.terminate()
            pool.join()
            shutil.rmtree(handover, ignore_errors=True)

    def _dask(
        self, units: Sequence[Unit], pending: list[int], weights: list[int], bar: Any, name: str
    ) -> Iterator[tuple[int, Record]]:
        distributed = _import_distributed()
        with _dask_client(self, distributed) as client:
            call = os.urandom(4).hex()
            futures = {
                client.submit(_call, *units[i], key=f"{name}-{i}-{call}", pure=False): i
                for i in pending
            }
            try:
                for future in distributed.as_completed(futures):
                    index = futures[future]
                    try:
                        record = future.result()
                    except distributed.KilledWorker:
                        raise ExecutionError(
                            f"{name} {index} was lost with every worker that ran it (killed, or "
                            "out of memory): run the command again (a checkpoint resumes it)"
                        ) from None
                    except distributed.comm.CommClosedError:
                        raise ExecutionError(
                            "lost the connection to the Dask scheduler: run the command again "
                            "(a checkpoint resumes it)"
                        ) from None
                    _advance(bar, weights[index])
                    yield index, record
            finally:
                client.cancel(list(futures), force=True)


def default_backend(workers: int = 1) -> Backend:
    """The backend of a library call that chose none: the Dask scheduler at
    :data:`SCHEDULER_VARIABLE` when it is set, else ``workers`` local processes."""
    return Backend.choose(workers)


def parse_cluster(text: str, workers: int) -> int:
    """``local`` (``workers`` workers) or ``local:N``: the size of a local Dask cluster."""
    kind, _, size = text.partition(":")
    if kind != "local":
        raise ExecutionError(
            f"--cluster: expected local or local:N, got {text!r} (for a remote cluster use "
            "--scheduler ADDRESS)"
        )
    if not size:
        return workers
    try:
        value = int(size)
    except ValueError:
        raise ExecutionError(f"--cluster local:N needs a whole number N, got {size!r}") from None
    if value < 1:
        raise ExecutionError(f"--cluster local:N needs N >= 1, got {value}")
    return value


def _call(function: Callable[..., Record], arguments: tuple) -> Record:
    return function(*arguments)


def _call_to_file(folder: str, function: Callable[..., Record], arguments: tuple) -> str:
    """Run a unit in a pool worker and leave its record in a new file of ``folder``; returns
    the file's path (see :meth:`Backend._pool`)."""
    record = function(*arguments)
    descriptor, path = tempfile.mkstemp(dir=folder, suffix=".pickle")
    with os.fdopen(descriptor, "wb") as file:
        pickle.dump(record, file, protocol=pickle.HIGHEST_PROTOCOL)
    return path


def _collect(path: str) -> Record:
    """The record a pool worker left in ``path``, which is then removed."""
    with open(path, "rb") as file:
        record = pickle.load(file)
    os.unlink(path)
    return record


def _advance(bar: Any, count: int) -> None:
    if bar is not None:
        bar.update(count)


def _serial(
    units: Sequence[Unit], pending: list[int], weights: list[int], bar: Any, name: str
) -> Iterator[tuple[int, Record]]:
    global _tick_target
    previous = _tick_target
    _tick_target = bar.update if bar is not None else None
    try:
        for index in pending:
            yield index, _call(*units[index])
    finally:
        _tick_target = previous


def _drain(ticks: Any, bar: Any) -> None:
    while not ticks.empty():
        _advance(bar, ticks.get())


def _pool_processes(pool: Any) -> set[int]:
    """The process ids of a pool's workers (a pool replaces a worker that died)."""
    return {process.pid for process in getattr(pool, "_pool", [])}


def _import_distributed() -> Any:
    try:
        import distributed
    except ImportError:
        raise ExecutionError(
            "the Dask backends need the 'distributed' package: pip install 'im_drake[dask]'"
        ) from None
    return distributed


def connect_timeout() -> float:
    """Seconds to wait for a Dask scheduler: Dask's ``distributed.comm.timeouts.connect``
    (environment variable ``DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT``, default 30 s)."""
    import dask.config
    from dask.utils import parse_timedelta

    return float(parse_timedelta(dask.config.get("distributed.comm.timeouts.connect"), "s"))


@contextmanager
def local_scheduler(backend: Backend) -> Iterator[str | None]:
    """The scheduler address of ``backend`` for other processes to use: a local cluster started
    for the block, or the given scheduler; None for the pool."""
    if backend.cluster is None:
        yield backend.scheduler
        return
    distributed = _import_distributed()
    with _local_cluster(backend.cluster, distributed) as cluster:
        yield cluster.scheduler_address


@contextmanager
def _local_cluster(workers: int, distributed: Any) -> Iterator[Any]:
    """A local Dask cluster whose worker processes leave Ctrl-C to this one (they are started
    with SIGINT ignored, which Python keeps) and whose logs stay quiet."""
    import logging

    in_main_thread = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN) if in_main_thread else None
    try:
        cluster = distributed.LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            dashboard_address=":0",
            silence_logs=logging.CRITICAL,
        )
    finally:
        if in_main_thread:
            signal.signal(signal.SIGINT, previous)
    try:
        yield cluster
    finally:
        cluster.close()


@contextmanager
def _dask_client(backend: Backend, distributed: Any) -> Iterator[Any]:
    if backend.cluster is not None:
        with _local_cluster(backend.cluster, distributed) as cluster:
            with distributed.Client(cluster) as client:
                yield client
        return
    timeout = connect_timeout()
    try:
        client = distributed.Client(backend.scheduler, timeout=timeout)
    except (OSError, TimeoutError, ValueError) as error:
        raise ExecutionError(
            f"cannot reach the Dask scheduler at {backend.scheduler!r} within {timeout:g} s "
            f"({type(error).__name__}); start one with `dask scheduler` and workers with "
            f"`dask worker ADDRESS`, or check --scheduler / {SCHEDULER_VARIABLE}"
        ) from None
    with client:
        yield client


# -- records ---------------------------------------------------------------------------------------


def text_array(text: str) -> np.ndarray:
    """A string as a 0-d unicode array: a record field that loads without pickle."""
    return np.array(text, dtype=np.str_)


def array_text(array: np.ndarray) -> str:
    return str(array[()])
