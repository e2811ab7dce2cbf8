"""Executors of a batch's runs, all behind one small interface (`Pool`):

- ProcessPool: long-lived local worker processes (multiprocessing, spawn), one run at a time each;
- RayPool: one Ray actor per worker (optional extra vdm-traffic[cluster], imported only here);
- SequentialPool: every run in the current process, one after another (debugging: pdb, profilers).

Each runs `vdm_traffic.batch.runs.execute_run` per run (libsumo is one SUMO per process at a time:
a run starts and closes its SUMO, so a process runs any number of runs one after another).
"""

from __future__ import annotations

import math
import os
import signal
import tempfile
import time
from pathlib import Path
from typing import Any, Callable, Protocol, runtime_checkable

from vdm_traffic.batch.matrix import RunSpec
from vdm_traffic.batch.results import STATUS_FILE
from vdm_traffic.batch.runs import execute_run, fail_partial, finalize, fresh_partial
from vdm_traffic.console import sumo_messages_to_log_only
from vdm_traffic.errors import InputError, one_line

EXECUTORS = ("process", "ray", "sequential")
FIRST_RUN_ALLOWANCE = 60.0  # s added to a worker's first run's timeout: spawn, imports, first SUMO start

# hook(event, run, pid): called in the parent when a worker starts a run (event "started"; pid None on Ray)
Hook = Callable[[str, RunSpec, int | None], None]
# on_done(run, status, worker slot, that worker's run number (1 = its first), latency dispatch-to-result in s)
OnDone = Callable[[RunSpec, dict, int, int, float], None]


@runtime_checkable
class Pool(Protocol):
    """Runs a batch's pending runs. `run` returns when every run is done: each one's directory is
    runs_dir/<run_id>/ with its status.json (failed with a reason if it raised, died or timed out),
    and `on_done` has been called for it. After `run`: `close()`; on an exception: `kill()`."""

    def run(self, pending: list[RunSpec], runs_dir: Path, on_done: OnDone, hook: Hook | None) -> None: ...

    def close(self) -> None: ...

    def kill(self) -> None: ...


def make_pool(executor: str, workers: int, address: str | None = None) -> Pool:
    """The pool of an executor name (EXECUTORS); `workers` is ignored by "sequential"."""
    check_executor(executor)
    if executor == "process":
        return ProcessPool(workers)
    if executor == "ray":
        return RayPool(workers, address)
    return SequentialPool()


def check_executor(executor: str) -> None:
    if executor not in EXECUTORS:
        raise InputError(f"--executor must be one of {', '.join(EXECUTORS)}, got {executor!r}")


def require_ray():
    try:
        import ray
    except ImportError:
        raise InputError("--executor ray needs Ray: pip install 'vdm-traffic[cluster]'") from None
    return ray


def _first_run_allowance(slot: dict) -> float:
    return FIRST_RUN_ALLOWANCE if slot["count"] == 1 else 0.0


def _died(exitcode: int | None) -> str:
    if exitcode is not None and exitcode < 0:
        try:
            name = signal.Signals(-exitcode).name
        except ValueError:
            name = "?"
        return f"worker died: signal {-exitcode} ({name})"
    return f"worker died: exit code {exitcode}"


# -- in this process -----------------------------------------------------------------------------
class SequentialPool:
    """Every run in the calling process, one after another: breakpoints and pdb work in the run.
    No timeout (the matrix's `timeout` does not apply); a run that raises is recorded as failed
    with its reason, like in a worker; a crash of SUMO itself ends the batch. While a run executes
    stderr goes nowhere (SUMO's messages are in its sumo.log); stdout and pdb are untouched."""

    def __init__(self) -> None:
        self.count = 0

    def run(self, pending: list[RunSpec], runs_dir: Path, on_done: OnDone, hook: Hook | None) -> None:
        for run in pending:
            partial = fresh_partial(runs_dir, run.run_id)
            self.count += 1
            sent = time.perf_counter()
            if hook is not None:
                hook("started", run, os.getpid())
            with sumo_messages_to_log_only():  # as `vdm-traffic run`: the console is for the progress bar
                status = execute_run(run.task(), partial)
            finalize(runs_dir, run.run_id)
            on_done(run, status, 0, self.count, time.perf_counter() - sent)

    def close(self) -> None:
        pass

    kill = close


# -- local worker processes ----------------------------------------------------------------------
def _quiet_worker() -> None:
    """Workers: Ctrl-C is the parent's business; SUMO's console chatter goes nowhere (it is in sumo.log)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 1)
    os.dup2(devnull, 2)
    os.close(devnull)


def _worker_main(conn) -> None:
    """A process-executor worker: runs tasks one after another until it receives None."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    import vdm_traffic.simulation  # noqa: F401 - the expensive import (libsumo), once per worker

    _quiet_worker()  # after the import: an import error still reaches the console

    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            return
        if msg is None:
            return
        task, run_dir = msg
        conn.send(("started", task["run_id"], os.getpid()))
        status = execute_run(task, Path(run_dir))
        conn.send(("done", task["run_id"], status))


class ProcessPool:
    """Long-lived worker processes, one run at a time each; death and timeouts seen by the parent."""

    def __init__(self, n: int) -> None:
        import multiprocessing as mp

        self.ctx = mp.get_context("spawn")
        self.slots: list[dict[str, Any]] = [self._start() for _ in range(n)]

    def _start(self) -> dict[str, Any]:
        parent, child = self.ctx.Pipe()
        proc = self.ctx.Process(target=_worker_main, args=(child,), daemon=True, name="vdm-batch-worker")
        proc.start()
        child.close()
        return {"proc": proc, "conn": parent, "run": None, "count": 0, "sent": 0.0, "deadline": math.inf}

    def _replace(self, i: int) -> None:
        slot = self.slots[i]
        proc = slot["proc"]
        if proc.is_alive():
            proc.kill()
        proc.join(5)
        slot["conn"].close()
        self.slots[i] = self._start()

    def run(self, pending: list[RunSpec], runs_dir: Path, on_done: OnDone, hook: Hook | None) -> None:
        from multiprocessing.connection import wait

        queue = list(pending)
        while queue or any(s["run"] is not None for s in self.slots):
            for i, slot in enumerate(self.slots):
                if slot["run"] is None and queue:
                    run = queue.pop(0)
                    partial = fresh_partial(runs_dir, run.run_id)
                    slot["count"] += 1
                    sent = time.perf_counter()  # a new worker's start-up (imports) is allowed on top
                    slot.update(run=run, sent=sent, deadline=sent + run.timeout + _first_run_allowance(slot))
                    slot["conn"].send((run.task(), str(partial)))
            busy = [s for s in self.slots if s["run"] is not None]
            now = time.perf_counter()
            wake = min(s["deadline"] for s in busy) - now
            ready = set(wait([s["conn"] for s in busy] + [s["proc"].sentinel for s in busy],
                             timeout=max(0.0, wake) if math.isfinite(wake) else None))
            for i, slot in enumerate(self.slots):
                run = slot["run"]
                if run is None:
                    continue
                dead = False
                if slot["conn"] in ready or slot["proc"].sentinel in ready:
                    try:
                        while slot["conn"].poll():
                            kind, run_id, payload = slot["conn"].recv()
                            if kind == "started":
                                slot["deadline"] = time.perf_counter() + run.timeout
                                if hook is not None:
                                    hook("started", run, payload)
                            elif kind == "done":
                                latency = time.perf_counter() - slot["sent"]
                                finalize(runs_dir, run_id)
                                slot["run"] = None
                                on_done(run, payload, i, slot["count"], latency)
                                break
                    except (EOFError, OSError):
                        dead = True
                    if slot["run"] is not None and (dead or not slot["proc"].is_alive()):
                        slot["proc"].join(5)
                        reason = _died(slot["proc"].exitcode)
                        self._fail(i, runs_dir, on_done, reason)
                        continue
                if slot["run"] is not None and time.perf_counter() > slot["deadline"]:
                    self._fail(i, runs_dir, on_done, f"timeout after {run.timeout:g} s")

    def _fail(self, i: int, runs_dir: Path, on_done: OnDone, reason: str) -> None:
        slot = self.slots[i]
        run, count, sent = slot["run"], slot["count"], slot["sent"]
        self._replace(i)  # kill (if still alive) before touching its directory
        status = fail_partial(runs_dir, run, reason)
        on_done(run, status, i, count, time.perf_counter() - sent)

    def close(self) -> None:
        for slot in self.slots:
            try:
                slot["conn"].send(None)
            except (OSError, ValueError):
                pass
        for slot in self.slots:
            slot["proc"].join(2)
            if slot["proc"].is_alive():
                slot["proc"].kill()
                slot["proc"].join(2)
            slot["conn"].close()

    def kill(self) -> None:
        for slot in self.slots:
            if slot["proc"].is_alive():
                slot["proc"].kill()
            slot["proc"].join(2)
            slot["conn"].close()


# -- Ray ------------------------------------------------------------------------------------------
class RayWorker:
    """A Ray actor: one process that keeps running runs (SUMO restarted in the same process).
    Results come back as file contents, so the cluster needs no shared file system for outputs
    (the scenario and network files must be at the same paths on every node)."""

    def __init__(self) -> None:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        import vdm_traffic.simulation  # noqa: F401

    def pid(self) -> int:
        return os.getpid()

    def run(self, task: dict[str, Any]) -> tuple[dict[str, Any], dict[str, bytes]]:
        with tempfile.TemporaryDirectory(prefix="vdm-batch-") as tmp:
            status = execute_run(task, Path(tmp))
            files = {p.name: p.read_bytes() for p in Path(tmp).iterdir() if p.is_file() and p.name != STATUS_FILE}
        return status, files


class RayPool:
    """One RayWorker actor per worker (1 CPU each); the driver writes the returned files into runs_dir."""

    def __init__(self, n: int, address: str | None) -> None:
        ray = require_ray()
        self.ray = ray
        self.owns = False
        if not ray.is_initialized():
            ray.init(address=address, log_to_driver=False, include_dashboard=False)
            self.owns = True
        self.actor_cls = ray.remote(num_cpus=1, max_restarts=0, max_task_retries=0)(RayWorker)
        self.slots: list[dict[str, Any]] = [self._start() for _ in range(n)]

    def _start(self) -> dict[str, Any]:
        return {"actor": self.actor_cls.remote(), "ref": None, "run": None, "count": 0, "sent": 0.0}

    def run(self, pending: list[RunSpec], runs_dir: Path, on_done: OnDone, hook: Hook | None) -> None:
        ray = self.ray
        from vdm_traffic.recording import atomic_write, write_json

        queue = list(pending)
        while queue or any(s["run"] is not None for s in self.slots):
            for slot in self.slots:
                if slot["run"] is None and queue:
                    run = queue.pop(0)
                    slot.update(run=run, ref=slot["actor"].run.remote(run.task()), sent=time.perf_counter())
                    slot["count"] += 1
                    if hook is not None:
                        hook("started", run, None)
            busy = [s for s in self.slots if s["run"] is not None]
            now = time.perf_counter()
            # the first run of an actor includes its start-up: allow it on top of the run's limit
            deadline = min(s["sent"] + s["run"].timeout + _first_run_allowance(s) for s in busy)
            ready, _ = ray.wait([s["ref"] for s in busy], num_returns=1, timeout=max(0.0, deadline - now))
            for i, slot in enumerate(self.slots):
                run = slot["run"]
                if run is None:
                    continue
                latency = time.perf_counter() - slot["sent"]
                if slot["ref"] in ready:
                    try:
                        status, files = ray.get(slot["ref"])
                    except ray.exceptions.RayActorError as err:
                        self._fail(i, runs_dir, on_done, f"worker died: {one_line(err)[:300]}")
                        continue
                    except Exception as err:  # noqa: BLE001
                        self._fail(i, runs_dir, on_done, one_line(err)[:300])
                        continue
                    partial = fresh_partial(runs_dir, run.run_id)
                    for name, data in files.items():
                        atomic_write(partial / name, lambda tmp, data=data: tmp.write_bytes(data))
                    write_json(status, partial / STATUS_FILE)
                    finalize(runs_dir, run.run_id)
                    slot.update(run=None, ref=None)
                    on_done(run, status, i, slot["count"], latency)
                elif latency > run.timeout + _first_run_allowance(slot):
                    self._fail(i, runs_dir, on_done, f"timeout after {run.timeout:g} s")

    def _fail(self, i: int, runs_dir: Path, on_done: OnDone, reason: str) -> None:
        slot = self.slots[i]
        run, count, sent = slot["run"], slot["count"], slot["sent"]
        try:
            self.ray.kill(slot["actor"], no_restart=True)
        except Exception:  # noqa: BLE001 - already gone
            pass
        self.slots[i] = self._start()
        status = fail_partial(runs_dir, run, reason)
        on_done(run, status, i, count, time.perf_counter() - sent)

    def close(self) -> None:
        for slot in self.slots:
            try:
                self.ray.kill(slot["actor"], no_restart=True)
            except Exception:  # noqa: BLE001
                pass
        if self.owns:
            self.ray.shutdown()

    kill = close
