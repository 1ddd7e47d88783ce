"""One seam for running many independent jobs: a local process pool or a Ray cluster.

A caller maps ``fn(context, job)`` over picklable jobs. ``context`` is what every job reads (a
world's tables, model weights): the local pool hands it to forked workers without pickling, Ray
puts it in the object store once. Each job writes its own output atomically (``generator/io.py``)
and the caller leaves out jobs whose output exists, so every backend writes the same files, resumes
the same way and may be swapped between runs. A job's result must depend only on its context and
its job (seeds keyed by the job), never on which worker ran it or in what order.

    backend = Backend("ray", address="10.0.0.5:6379", gpus_per_job=1)
    results = run_jobs(simulate_chunk, ctx, todo, backend, on_done=lambda i, r: bar.update(1))
"""

from __future__ import annotations

import contextlib
import multiprocessing
import pickle
import queue
import signal
import socket
import sys
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Any

from generator.errors import ExecutorError

BACKENDS = ("local", "ray")
RAY_EXTRA_HINT = "install the extra: pip install 'psp[ray]'"
# How long the driver waits for a TCP connection to a cluster's address before giving up. A handshake
# inside one data centre takes milliseconds and across continents a few hundred; 10 s is the default of
# many cluster clients (e.g. redis-py's socket_connect_timeout examples) and long enough for a busy head.
CONNECT_TIMEOUT_S = 10.0
# Ray's own default for tasks whose worker process dies (ray.remote max_retries); a job that raises
# is not retried: its inputs are deterministic, so it would raise again.
MAX_RETRIES = 3
# How often the local pool's driver checks for a worker that died without reporting (seconds).
POLL_S = 1.0
JOIN_S = 10.0  # s a terminated worker gets to exit before it is killed


@dataclass(frozen=True)
class Backend:
    """Where jobs run.

    ``workers``: local processes (1 = in this process), or the CPUs of the local Ray instance this
    starts when no ``address`` is given. ``address``: a running Ray cluster (``host:port``,
    ``ray://host:port`` or ``auto``). ``gpus_per_job``: Ray's ``num_gpus`` per task (set it when the
    jobs use CUDA). ``max_retries``: Ray's retries of a task whose worker died.
    """

    kind: str = "local"
    workers: int = 1
    address: str | None = None
    gpus_per_job: float = 0.0
    max_retries: int = MAX_RETRIES
    connect_timeout_s: float = CONNECT_TIMEOUT_S

    def validate(self) -> Backend:
        if self.kind not in BACKENDS:
            raise ExecutorError(
                f"unknown backend {self.kind!r}; expected one of {', '.join(BACKENDS)}", field="backend"
            )
        if isinstance(self.workers, bool) or not isinstance(self.workers, int) or self.workers < 1:
            raise ExecutorError(f"expected workers >= 1, got {self.workers!r}", field="workers")
        if self.address is not None and self.kind != "ray":
            raise ExecutorError(
                "an address needs the ray backend", field="address", hint="add --backend ray, or drop --address"
            )
        if not self.gpus_per_job >= 0 or not self.max_retries >= 0:
            raise ExecutorError("gpus_per_job and max_retries must be >= 0", field="backend")
        return self

    def on_device(self, cuda: bool) -> Backend:
        """This backend for jobs that run on CUDA when ``cuda``: one GPU per Ray task (a local backend is
        returned as it is)."""
        if cuda and self.kind == "ray":
            return replace(self, gpus_per_job=1.0)
        return self

    def preflight(self) -> Backend:
        """Validate, and for Ray check the extra is installed and the address answers: call it before
        writing anything, so a backend that cannot run leaves no half-built output."""
        self.validate()
        if self.kind == "ray":
            import_ray()
            if self.address is not None:
                check_reachable(self.address, self.connect_timeout_s)
        return self


def run_jobs(
    fn: Callable[[Any, Any], Any],
    context: Any,
    jobs: Sequence,
    backend: Backend = Backend(),
    on_done: Callable[[int, Any], None] | None = None,
) -> list:
    """``[fn(context, job) for job in jobs]``, run on ``backend``; ``on_done(i, result)`` as each finishes.

    ``fn`` must be a module-level function (workers import it by name). Results come back in job order.
    """
    backend = backend.validate()
    jobs = list(jobs)
    results: list = [None] * len(jobs)

    def done(i: int, value: Any) -> None:
        results[i] = value
        if on_done is not None:
            on_done(i, value)

    if not jobs:
        return results
    if backend.kind == "ray":
        _run_ray(fn, context, jobs, backend, done)
    elif backend.workers == 1 or len(jobs) == 1:
        with one_torch_thread():
            for i, job in enumerate(jobs):
                done(i, fn(context, job))
    else:
        _run_pool(fn, context, jobs, backend.workers, done)
    return results


def _one_thread() -> None:
    """Worker processes run one torch thread each: the parallelism is across jobs, not inside them."""
    import torch  # lazy: the executor's callers that run no torch job (psp fit's pilot, tests) skip its import

    torch.set_num_threads(1)


@contextlib.contextmanager
def one_torch_thread():
    """Run jobs in this process with one torch thread, as a worker does (the old count is restored after).
    A float reduction split over 2 threads can differ in its last bits from one thread: a K rollout's
    keyframes and score did (0.01868563 against 0.01868564), so without this the one-process rows were not
    those of the workers."""
    import torch  # lazy, as in _one_thread

    old = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(old)


# --------------------------------------------------------------------------- local process pool


def _serve(fn, context, todo, done) -> None:
    """A forked worker: run jobs from ``todo`` until the ``None`` sentinel, report each to ``done``. A fork keeps
    the parent's signal handlers: a SIGTERM handler of the caller (torch's elastic launcher installs one, so do
    test runners and services) would let the driver's ``terminate`` raise inside the worker's exit instead of
    ending it, and the driver's join then waits forever. The worker takes the default back."""
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    _one_thread()
    while (item := todo.get()) is not None:
        i, job = item
        try:
            done.put((i, True, fn(context, job)))
        except BaseException as exc:  # reported to the driver, which raises it
            done.put((i, False, _picklable(exc)))
            return


def _picklable(exc: BaseException) -> BaseException:
    try:
        pickle.dumps(exc)
        return exc
    except Exception:
        return RuntimeError("".join(traceback.format_exception(exc)))


def _run_pool(fn, context, jobs: list, workers: int, done: Callable[[int, Any], None]) -> None:
    """Forked processes sharing ``context`` by fork (never pickled); a worker that dies is an error."""
    ray = sys.modules.get("ray")
    if ray is not None and getattr(ray, "is_initialized", lambda: False)():
        # a forked child inherits Ray's gRPC client without its threads and crashes when it is collected
        raise ExecutorError(
            "cannot fork local workers from a process connected to Ray",
            field="local",
            hint="use the ray backend here, or one local worker, or disconnect (ray.shutdown())",
        )
    mp = multiprocessing.get_context("fork")
    todo, results = mp.Queue(), mp.Queue()
    for item in enumerate(jobs):
        todo.put(item)
    n = min(workers, len(jobs))
    for _ in range(n):
        todo.put(None)
    procs = [mp.Process(target=_serve, args=(fn, context, todo, results), daemon=True) for _ in range(n)]
    for p in procs:
        p.start()
    try:
        left, all_gone = len(jobs), False
        while left:
            try:
                i, ok, value = results.get(timeout=POLL_S)
            except queue.Empty:
                if all_gone:  # every worker had exited a poll ago and nothing more came
                    raise ExecutorError(
                        f"the workers exited with {left} job(s) unreported (a result that cannot be pickled?)",
                        field="local",
                    ) from None
                _check_alive(procs)
                all_gone = all(p.exitcode is not None for p in procs)
                continue
            if not ok:
                raise value
            done(i, value)
            left -= 1
    finally:
        for p in procs:
            if p.is_alive():
                p.terminate()
        for p in procs:
            p.join(JOIN_S)
            if p.is_alive():  # a job that ignores SIGTERM itself
                p.kill()
                p.join()


def _check_alive(procs) -> None:
    dead = [p.exitcode for p in procs if p.exitcode not in (None, 0)]
    if dead:
        raise ExecutorError(
            f"a worker process died (exit code {dead[0]}) before finishing its job",
            field="local",
            hint="rerun the command: finished jobs are kept, the rest resume",
        )


# --------------------------------------------------------------------------- Ray


def _ray_job(fn, context, job):
    """A Ray task: ``context`` is read from this node's object store (put once by the driver, shipped once
    per node; each task deserialises it, numpy arrays without a copy)."""
    _one_thread()
    return fn(context, job)


def import_ray():
    """The ``ray`` module, or an ExecutorError naming the extra to install."""
    try:
        import ray
    except ImportError as exc:
        raise ExecutorError(
            "the ray backend needs Ray, which is not installed", field="backend", hint=RAY_EXTRA_HINT
        ) from exc
    return ray


def check_reachable(address: str, timeout_s: float = CONNECT_TIMEOUT_S) -> None:
    """Fail within ``timeout_s`` when nothing accepts TCP connections at ``address`` (host:port)."""
    if address == "auto":
        return  # Ray finds the local cluster from its session files
    host, sep, port = address.removeprefix("ray://").rpartition(":")
    if not sep or not host or not port.isdigit():
        raise ExecutorError(
            f"expected a Ray address host:port, ray://host:port or auto, got {address!r}", field="address"
        )
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=timeout_s).close()
    except OSError as exc:
        raise ExecutorError(
            f"cannot reach a Ray cluster at {address} within {timeout_s:g} s ({exc})",
            field="address",
            hint="start it with `ray start --head` or check the address",
        ) from exc


def _ray_connect(ray, backend: Backend) -> bool:
    """Connect to (or start) Ray; True when this call started it (and so must shut it down). A process
    already connected keeps its connection: ``backend.address`` is then not used."""
    if ray.is_initialized():
        return False
    if backend.address is None:
        ray.init(num_cpus=backend.workers, include_dashboard=False, log_to_driver=False)
    else:
        check_reachable(backend.address, backend.connect_timeout_s)
        ray.init(address=backend.address, log_to_driver=False)
    return True


def _run_ray(fn, context, jobs: list, backend: Backend, done: Callable[[int, Any], None]) -> None:
    """One Ray task per job, the context put once; progress from ``ray.wait`` on the driver."""
    ray = import_ray()
    started = _ray_connect(ray, backend)
    try:
        ctx_ref = ray.put(context)
        task = ray.remote(_ray_job).options(
            num_cpus=1, num_gpus=backend.gpus_per_job, max_retries=backend.max_retries, retry_exceptions=False
        )
        index = {task.remote(fn, ctx_ref, job): i for i, job in enumerate(jobs)}
        pending = list(index)
        try:
            while pending:
                ready, pending = ray.wait(pending, num_returns=1)
                done(index[ready[0]], _ray_result(ray, ready[0]))
        finally:
            for ref in pending:
                ray.cancel(ref, force=True)
    finally:
        if started:
            ray.shutdown()


def _ray_result(ray, ref):
    """A task's result; the job's own error re-raised as itself, a lost worker as an ExecutorError."""
    try:
        return ray.get(ref)
    except ray.exceptions.RayTaskError as exc:
        cause = getattr(exc, "cause", None)
        raise (cause if isinstance(cause, BaseException) else exc) from None
    except (ray.exceptions.WorkerCrashedError, ray.exceptions.NodeDiedError, ray.exceptions.ObjectLostError) as exc:
        raise ExecutorError(
            f"a Ray worker died and its retries were spent: {exc}",
            field="ray",
            hint="rerun the command: finished jobs are kept, the rest resume",
        ) from exc
