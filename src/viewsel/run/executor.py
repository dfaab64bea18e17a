"""Where many independent pieces of work run: here, on a local process pool, or on a Dask cluster.

`run-all` (an op's stages after plan), `viewsel sweep` (its points) and `viewsel experiments` (its runs) hand
their pieces of work to one of these and never learn which:

- ``inline`` (``--jobs 1``): each piece runs in this process when it is submitted, in the order submitted.
- ``local`` (the default, ``--jobs N``, default the cores this process may use): a pool of N processes started
  fresh (``spawn``: no inherited open3d or pybullet state); each dies with this process (Linux
  ``PR_SET_PDEATHSIG``), so a killed command leaves no worker writing its files.
- ``dask`` (``--executor dask --scheduler ADDRESS``): the workers of a running Dask distributed cluster, which
  need viewsel installed and the run folder on a filesystem they share with this machine.

A piece of work is a module-level function and picklable arguments; what it returns (or raises) comes back
through ``wait_any``. ``slots`` says how many pieces run at once, so a caller keeps that many submitted and
chooses the next by its own priority (run-all: the earliest op first). ``stop()`` cancels what is pending and,
for the local pool, ends the workers at once (a staged stage killed so leaves only whole files; the caller
clears its staging leftovers).
"""

from __future__ import annotations

import concurrent.futures as cf
import ctypes
import multiprocessing
import os
import re
import signal
import socket
import time
import uuid
from typing import Any, Callable, Iterable, Optional
from urllib.parse import urlsplit

from viewsel.io.errors import ViewselError

EXECUTORS = ("local", "dask")


def default_jobs() -> int:
    """``$VIEWSEL_JOBS`` if set, else the cores this process may use."""
    env = os.environ.get("VIEWSEL_JOBS", "").strip()
    if env:
        try:
            n = int(env)
        except ValueError:
            raise ViewselError(f"VIEWSEL_JOBS={env!r}: not a whole number; set it to 1 or more, or unset it") from None
        if n < 1:
            raise ViewselError(f"VIEWSEL_JOBS={env}: must be 1 or more")
        return n
    return usable_cores()


def usable_cores() -> int:
    """The cores this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


class Executor:
    """The interface every executor has (see the module docstring)."""

    name = "inline"
    slots = 1

    def submit(self, fn: Callable, *args: Any, key: str = "") -> cf.Future:
        raise NotImplementedError

    def wait_any(self, futures: Iterable) -> tuple[set, set]:
        """Block until at least one of ``futures`` is done; returns (done, not done)."""
        raise NotImplementedError

    def stop(self) -> None:
        """Cancel every pending piece and end running ones as soon as possible."""

    def close(self) -> None:
        """Release the workers (after the last result is in)."""

    def describe(self) -> str:
        return self.name

    def __enter__(self) -> "Executor":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is not None:
            self.stop()
        self.close()


class InlineExecutor(Executor):
    """Runs each piece in this process, at once (``--jobs 1``): the order is the submission order, and an
    interrupt goes straight through."""

    def submit(self, fn: Callable, *args: Any, key: str = "") -> cf.Future:
        fut: cf.Future = cf.Future()
        try:
            fut.set_result(fn(*args))
        except Exception as e:  # a KeyboardInterrupt or a signal is not the piece's result
            fut.set_exception(e)
        return fut

    def wait_any(self, futures: Iterable) -> tuple[set, set]:
        futures = set(futures)
        return futures, set()


def _worker_init(cores: int) -> None:
    """In each pool worker: die with the parent (whatever kills it), leave Ctrl-C to the parent (which stops the
    pool), and let stages that fork render processes use only this worker's share of the cores."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    os.environ["VIEWSEL_CORES"] = str(cores)
    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        PR_SET_PDEATHSIG = 1
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
        if os.getppid() == 1:  # the parent died before the line above
            os._exit(1)
    except OSError:  # not Linux: the pool's own shutdown ends the workers
        pass


class LocalExecutor(Executor):
    """A pool of ``jobs`` fresh processes on this machine."""

    name = "local"

    def __init__(self, jobs: int):
        self.slots = jobs
        cores = max(1, default_cores() // jobs)
        self._pool = cf.ProcessPoolExecutor(max_workers=jobs, mp_context=multiprocessing.get_context("spawn"),
                                            initializer=_worker_init, initargs=(cores,))

    def submit(self, fn: Callable, *args: Any, key: str = "") -> cf.Future:
        return self._pool.submit(fn, *args)

    def wait_any(self, futures: Iterable) -> tuple[set, set]:
        done, pending = cf.wait(list(futures), return_when=cf.FIRST_COMPLETED)
        return set(done), set(pending)

    def stop(self) -> None:
        procs = list(getattr(self._pool, "_processes", {}).values())
        self._pool.shutdown(wait=False, cancel_futures=True)
        for p in procs:
            if p.is_alive():
                p.kill()
        for p in procs:
            p.join(timeout=10)

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)

    def describe(self) -> str:
        return f"local pool of {self.slots} processes"


def _no_scheduler(address: str, why) -> ViewselError:
    return ViewselError(f"--scheduler {address}: no Dask scheduler answered ({why}); start one with `dask scheduler` "
                        f"and a worker with `dask worker ADDRESS`, or use --executor local")


def _refused(address: str) -> None:
    """A TCP scheduler address that refuses a connection is an error at once: Dask's own client would retry it
    for its whole 10 s timeout. An address that accepts, or that is not plain TCP, is left to the client."""
    parts = urlsplit(address if "://" in address else f"tcp://{address}")
    try:
        host, port = parts.hostname, parts.port
    except ValueError:  # not host:port; the client says what is wrong
        return
    if parts.scheme != "tcp" or not host or port is None:
        return
    try:
        socket.create_connection((host, port), timeout=2.0).close()
    except ConnectionRefusedError:
        raise _no_scheduler(address, "connection refused") from None
    except OSError:  # unreachable or slow: the client's timeout decides
        return


class DaskExecutor(Executor):
    """The workers of a Dask distributed cluster: ``scheduler`` is its address (``tcp://host:8786``) or a
    ``distributed`` cluster object (``LocalCluster``)."""

    name = "dask"

    def __init__(self, scheduler: Any):
        try:
            from distributed import Client
        except ImportError as e:  # pragma: no cover - a dependency
            raise ViewselError(f"--executor dask needs dask[distributed] ({e}); run make setup") from None
        if isinstance(scheduler, str):
            _refused(scheduler)
        try:
            self._client = Client(scheduler, timeout="10s", set_as_default=False)
        except (OSError, TimeoutError) as e:
            raise _no_scheduler(scheduler, e)
        threads = self._client.nthreads()
        if not threads:
            self._client.close()
            raise ViewselError(f"--scheduler {scheduler}: the cluster has no workers; start one with "
                               f"`dask worker {scheduler}`")
        self.slots = max(1, sum(threads.values()))
        self._futures: list = []

    def submit(self, fn: Callable, *args: Any, key: str = "") -> Any:
        fut = self._client.submit(fn, *args, key=f"{key or fn.__name__}-{uuid.uuid4().hex[:8]}", pure=False)
        self._futures.append(fut)
        return fut

    def wait_any(self, futures: Iterable) -> tuple[set, set]:
        futures = list(futures)
        while True:  # distributed.wait would need this client to be the process's default one
            done = {f for f in futures if f.done()}
            if done:
                return done, set(futures) - done
            time.sleep(0.05)

    def stop(self) -> None:
        live = [f for f in self._futures if not f.done()]
        if live:
            self._client.cancel(live, force=True)

    def close(self) -> None:
        self._client.close()

    def describe(self) -> str:
        return f"Dask cluster at {self._client.scheduler.address} ({self.slots} worker threads)"


def default_cores() -> int:
    """The cores this process may use (``$VIEWSEL_CORES`` inside a pool worker: its share)."""
    env = os.environ.get("VIEWSEL_CORES", "").strip()
    if env.isdigit() and int(env) >= 1:
        return int(env)
    return usable_cores()


def check_executor(kind: str = "local", jobs: Optional[int] = None, scheduler: Any = None) -> None:
    """Raise the one line for flags that cannot work together, before any work starts."""
    if kind not in EXECUTORS:
        raise ViewselError(f"--executor {kind}: unknown; choose one of {', '.join(EXECUTORS)}")
    if kind == "dask" and scheduler is None:
        raise ViewselError("--executor dask needs --scheduler ADDRESS (e.g. tcp://127.0.0.1:8786, from "
                           "`dask scheduler`)")
    if kind == "local" and scheduler is not None:
        raise ViewselError("--scheduler is for --executor dask; drop it, or add --executor dask")
    if kind == "dask" and isinstance(scheduler, str):
        check_address(scheduler)
    if jobs is not None and jobs < 1:
        raise ViewselError(f"--jobs {jobs}: must be 1 or more")
    if kind == "local" and jobs is None:
        default_jobs()  # a bad $VIEWSEL_JOBS
    if kind == "dask" and jobs is not None:
        raise ViewselError("--jobs is for --executor local (a Dask cluster runs as many as its workers have "
                           "threads); drop it")


SCHEMES = ("tcp", "tls", "ws", "wss", "ucx", "inproc")
"""The address schemes of a Dask scheduler."""


def check_address(address: str) -> None:
    """A Dask scheduler address is ``[SCHEME://]HOST:PORT`` (``SCHEMES``; port 1-65535), checked before any
    connection is tried: one line otherwise."""
    m = re.fullmatch(r"(?:(?P<scheme>[a-z]+)://)?(?P<host>\[[0-9a-fA-F:]+\]|[^:/\s]+):(?P<port>\d{1,5})/?", address)
    fix = "give it as tcp://HOST:PORT, e.g. tcp://127.0.0.1:8786 (`dask scheduler` prints it)"
    if m is None:
        raise ViewselError(f"--scheduler {address!r}: not a scheduler address; {fix}")
    if m["scheme"] is not None and m["scheme"] not in SCHEMES:
        raise ViewselError(f"--scheduler {address!r}: unknown scheme {m['scheme']!r} (one of {', '.join(SCHEMES)}); "
                           f"{fix}")
    if not 1 <= int(m["port"]) <= 65535:
        raise ViewselError(f"--scheduler {address!r}: port {m['port']} is outside 1-65535; {fix}")


def make_executor(kind: str = "local", jobs: Optional[int] = None, scheduler: Any = None,
                  n_tasks: Optional[int] = None) -> Executor:
    """The executor ``--executor KIND --jobs N --scheduler ADDRESS`` asks for. ``local`` with one job (or one
    piece of work, ``n_tasks``) runs inline: a pool would only add its start-up."""
    check_executor(kind, jobs, scheduler)
    if kind == "dask":
        return DaskExecutor(scheduler)
    jobs = default_jobs() if jobs is None else jobs
    if n_tasks is not None:
        jobs = min(jobs, max(1, n_tasks))
    return InlineExecutor() if jobs == 1 else LocalExecutor(jobs)


def for_each(executor: Executor, tasks: list[tuple[Any, Callable, tuple]], on_done: Callable[[Any, Any], None],
             key: Callable[[Any], str] = str) -> None:
    """Run every ``(id, fn, args)`` of ``tasks`` on ``executor``, as many at once as it has slots, in the order
    given; ``on_done(id, result)`` as each finishes (a piece that raised re-raises here). An interrupt stops the
    executor and goes on up."""
    queue = list(tasks)
    running: dict[Any, Any] = {}
    try:
        while queue or running:
            while queue and len(running) < executor.slots:
                i, fn, args = queue.pop(0)
                running[executor.submit(fn, *args, key=key(i))] = i
            over, _ = executor.wait_any(list(running))
            for fut in sorted(over, key=lambda f: running[f]):
                on_done(running.pop(fut), fut.result())
    except BaseException:
        executor.stop()
        raise
