"""Executors: run chunk tasks in-process, on a local process pool, or on a Dask cluster.

All three expose ``map_unordered(fn, tasks)``, yielding results as chunks finish;
the study runner does not know which one it has.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import threading
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool

IN_FLIGHT_PER_WORKER = 2
"""Chunks submitted ahead per worker: enough to keep workers busy, few enough that the
driver's memory does not grow with the number of chunks (results are dropped once stored)."""


class InlineExecutor:
    """Runs chunks one after another in this process (one worker)."""

    workers = 1

    def map_unordered(self, fn, tasks):
        for t in tasks:
            yield fn(t)

    def close(self, now: bool = False):
        pass


CONNECT_TIMEOUT_S = 10.0
"""How long `proxops study --scheduler` waits for a Dask scheduler before giving up (exit 2)."""


class ExecutorError(RuntimeError):
    """An executor that cannot be started (a scheduler that cannot be reached)."""


WATCHDOG_PERIOD_S = 0.5
"""How often a pool worker checks that the process driving it is still alive."""


def watch_driver(driver_pid: int) -> None:
    """Pool worker initializer: exit as soon as the driver is gone, however it died (SIGKILL included).

    The driver is not the worker's parent (the forkserver is), so the worker polls
    the driver's PID instead of relying on a parent-death signal.
    """

    stat = f"/proc/{driver_pid}/stat"

    def watch():
        while True:
            time.sleep(WATCHDOG_PERIOD_S)
            try:
                os.kill(driver_pid, 0)
            except (ProcessLookupError, PermissionError):  # gone (or the PID now belongs to another user)
                os._exit(1)
            try:  # a killed driver that its parent has not reaped yet is a zombie: as good as gone
                with open(stat) as f:
                    if f.read().rsplit(")", 1)[1].split()[0] == "Z":
                        os._exit(1)
            except (OSError, IndexError):
                pass

    threading.Thread(target=watch, name="proxops-driver-watchdog", daemon=True).start()


def watched_pool(workers: int) -> ProcessPoolExecutor:
    """A process pool of `workers` (forkserver where available, else spawn) whose workers exit within
    about a second of this process's death (`watch_driver`): the study's and the report's."""
    method = "forkserver" if "forkserver" in mp.get_all_start_methods() else "spawn"
    return ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context(method), initializer=watch_driver,
                               initargs=(os.getpid(),))


class WorkerLost(RuntimeError):
    """A pool worker died while running chunks (killed, most often for memory); `chunks` names those it held."""

    def __init__(self, chunks: list[str]):
        self.chunks = chunks
        super().__init__(f"a worker process died while running chunk {', '.join(chunks[:3])}"
                         f"{' and others' if len(chunks) > 3 else ''} (killed by the system, most often for lack of memory)")


class ProcessExecutor:
    """A local process pool (`watched_pool`) using `workers` cores."""

    def __init__(self, workers: int):
        self.workers = workers
        self._pool = watched_pool(workers)

    def map_unordered(self, fn, tasks):
        pending = iter(tasks)
        running, names = set(), {}
        try:
            while True:
                while len(running) < IN_FLIGHT_PER_WORKER * self.workers:
                    t = next(pending, None)
                    if t is None:
                        break
                    f = self._pool.submit(fn, t)
                    running.add(f)
                    names[f] = str(getattr(t, "name", t))
                if not running:
                    return
                done, running = wait(running, return_when=FIRST_COMPLETED)
                for f in done:
                    try:
                        result = f.result()
                    except BrokenProcessPool:
                        raise WorkerLost(sorted(names[g] for g in done | running if g in names)) from None
                    del names[f]
                    yield result
        finally:
            for f in running:
                f.cancel()

    def close(self, now: bool = False):
        """Shut the pool down: after the running chunks (default), or at once, terminating the workers."""
        if now:
            procs = list(getattr(self._pool, "_processes", {}).values())  # the pool has no public terminate
            self._pool.shutdown(wait=False, cancel_futures=True)
            for p in procs:
                p.terminate()
            for p in procs:
                p.join(timeout=5)
            return
        self._pool.shutdown(wait=True, cancel_futures=True)


def check_scheduler_file(path: str) -> None:
    """Refuse a file that is not a Dask scheduler file (JSON naming the scheduler's address), saying what is wrong;
    Dask itself only fails an assertion."""
    import json

    try:
        info = json.loads(open(path, "rb").read().decode("utf-8"))
    except OSError as e:
        raise ExecutorError(f"cannot read the scheduler file {path}: {e.strerror or e}") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ExecutorError(f"the scheduler file {path} is not JSON ({e}); give the file `dask scheduler "
                            "--scheduler-file` (or dask-jobqueue, dask-mpi) writes") from None
    if not isinstance(info, dict) or not isinstance(info.get("address"), str) or not info["address"].strip():
        raise ExecutorError(f"the scheduler file {path} names no scheduler address (a JSON object with \"address\": "
                            "\"tcp://HOST:PORT\"); give the file `dask scheduler --scheduler-file` writes")


class DaskExecutor:
    """Chunks on a Dask distributed cluster: a scheduler address, a scheduler file, or a cluster object.

    proxops must be importable on every worker (install the same version there).
    """

    def __init__(self, address: str | None = None, scheduler_file: str | None = None, cluster=None,
                 timeout_s: float | None = None):
        from proxops import extras

        try:
            extras.require("cluster", "a Dask cluster")
        except extras.MissingExtra as e:
            raise ExecutorError(str(e)) from None
        from distributed import Client

        timeout_s = CONNECT_TIMEOUT_S if timeout_s is None else timeout_s
        if cluster is None and scheduler_file is not None:
            check_scheduler_file(scheduler_file)
        what = "the cluster" if cluster is not None else (f"scheduler file {scheduler_file}" if scheduler_file else f"scheduler {address}")
        try:
            if cluster is not None:
                self._client = Client(cluster, timeout=timeout_s)
            elif scheduler_file is not None:
                self._client = Client(scheduler_file=scheduler_file, timeout=timeout_s)
            else:
                self._client = Client(address, timeout=timeout_s)
            self.workers = max(1, sum(self._client.nthreads().values()))
        except Exception as e:  # unreachable, malformed address, unreadable file, wrong protocol: all one error
            raise ExecutorError(f"cannot connect to {what} within {timeout_s:g} s: {type(e).__name__}: {e}".rstrip(": ")) from None

    def map_unordered(self, fn, tasks):
        from distributed import as_completed as dask_completed

        pending = iter(tasks)
        window = IN_FLIGHT_PER_WORKER * self.workers
        first = [self._client.submit(fn, t, pure=False) for t in _take(pending, window)]
        running = dask_completed(first)
        try:
            for f in running:
                result = f.result()
                f.release()  # the cluster may forget the result once we hold it
                for t in _take(pending, 1):
                    running.add(self._client.submit(fn, t, pure=False))
                yield result
        finally:
            running.clear()

    def close(self, now: bool = False):
        if now:
            self._client.cancel(list(self._client.futures.values()), force=True)
        self._client.close()


def _take(it, n):
    out = []
    for _ in range(n):
        t = next(it, None)
        if t is None:
            break
        out.append(t)
    return out


def make_executor(workers: int | None = None, scheduler: str | None = None, scheduler_file: str | None = None):
    """The executor for the CLI options: Dask if a scheduler is given, else local processes."""
    import os

    if scheduler or scheduler_file:
        return DaskExecutor(address=scheduler, scheduler_file=scheduler_file)
    n = workers or os.cpu_count() or 1
    return InlineExecutor() if n == 1 else ProcessExecutor(n)
