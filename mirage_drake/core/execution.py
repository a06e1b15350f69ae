"""Runs independent jobs in this process, a local process pool, or a Ray cluster: one code path.

``mirage study`` and ``mirage dataset`` hand their runs here. A job is a picklable argument of
a top-level function; results come back in completion order with their job. A job that raises
does not stop the others: the failures are raised together (``StudyError``) once every other
job has finished, so nothing finished is lost.
"""

from __future__ import annotations

import multiprocessing
import multiprocessing.connection
import multiprocessing.context
import os
import signal
import sys
import threading
import traceback
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Any

from tqdm import tqdm

from mirage_drake.core.errors import StudyError
from mirage_drake.core.interrupts import InterruptsDeferred, SignalName, WorkersIgnoreCtrlC

__all__ = ["RunJobs"]


def _OneThreadPerWorker() -> None:
    """Each worker is one run: numerical libraries must not spawn a thread per core each.
    Ctrl-C is the main process's to handle (it stops the workers): a terminal sends it to the
    whole process group, and a worker would only print a traceback. A pool's workers start
    with it ignored (``WorkersIgnoreCtrlC``); a Ray worker ignores it from here."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _EndWithTheStudy()
    for name in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ[name] = "1"
    # Lazy: torch (over a second to import) loads only where the network runs.
    import torch

    torch.set_num_threads(1)


def _EndWithTheStudy() -> None:
    """A pool worker ends at once when the process that started it dies.

    A study killed outright (SIGKILL, the machine's out-of-memory killer) cannot end its
    workers; without this they would finish their runs as orphans, holding the cores, and write
    results nobody collects (a new study resumes those runs anyway). A Ray worker is Ray's to
    manage; this is for the local pool's spawned workers.
    """
    parent = multiprocessing.parent_process()
    if parent is None:
        return

    def watch() -> None:
        multiprocessing.connection.wait([parent.sentinel])  # Readable once the parent is gone.
        os._exit(1)

    threading.Thread(target=watch, name="end with the study", daemon=True).start()


def _Call(function: Callable, job: Any) -> tuple[bool, Any]:
    """Runs one job; an exception comes back as its traceback text (picklable everywhere)."""
    try:
        return True, function(job)
    except Exception:  # noqa: BLE001 - reported with the job, after the others finish.
        return False, traceback.format_exc()


def _Progress(total: int, done: int, description: str, show: bool):
    # tqdm's rate (and so its ETA) counts only the jobs finished in this session.
    return tqdm(total=total, initial=done, desc=description, unit="run", file=sys.stderr,
                disable=not show, dynamic_ncols=True)


def RunJobs(
    function: Callable[[Any], Any],
    jobs: Sequence[Any],
    *,
    workers: int = 1,
    ray: str | None = None,
    description: str = "runs",
    already_done: int = 0,
    show_progress: bool = True,
    label: Callable[[Any], str] = str,
) -> Iterator[tuple[Any, Any]]:
    """Yields ``(job, function(job))`` as each job finishes.

    Args:
        function: A top-level function (workers import it by name).
        jobs: Its arguments, picklable.
        workers: Processes on this machine (1: in this process). With ``ray``, the most runs
            Ray runs at once on a local cluster it starts.
        ray: ``"auto"`` starts a local Ray cluster; any other value is a cluster address for
            ``ray.init(address=...)``. Needs the ``ray`` extra (``pip install mirage-drake[ray]``).
        description: The progress bar's label.
        already_done: Jobs finished before (a resumed study): the bar starts there.
        show_progress: Draws a progress bar with an ETA on stderr.
        label: Names a job in error messages.

    Raises:
        StudyError: ``workers`` < 1, Ray is missing or unreachable, or some jobs failed (after
            the others have finished; the message has each failure's traceback).
    """
    if workers < 1:
        raise StudyError(f"--workers must be at least 1, got {workers}.")
    jobs = list(jobs)
    failures: list[str] = []
    pool = None
    if ray is not None:
        outcomes = _RunOnRay(function, jobs, ray, workers)
    elif workers == 1:
        outcomes = _RunHere(function, jobs)
    else:  # The workers start before the bar shows.
        pool = _Pool(function, jobs, workers)
        outcomes = pool.Outcomes()
    try:
        with _Progress(len(jobs) + already_done, already_done, description,
                       show_progress) as bar:
            for job, (ok, value) in outcomes:
                bar.update(1)
                if ok:
                    yield job, value
                else:
                    failures.append(f"{label(job)} failed:\n{value}")
    except BaseException:
        if pool is not None:
            pool.End()
        raise
    if failures:
        raise StudyError(f"{len(failures)} of {len(jobs)} {description} failed; the others are "
                         "kept (run the same command again to retry these).\n\n"
                         + "\n".join(failures))


def _RunHere(function, jobs) -> Iterator[tuple[Any, tuple[bool, Any]]]:
    # One torch thread, as in a worker: the same seed gives the same numbers either way.
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        for job in jobs:
            yield job, _Call(function, job)
    finally:
        torch.set_num_threads(threads)


class _WorkerProcess(multiprocessing.context.SpawnProcess):
    """A spawned worker that starts with SIGINT ignored (``WorkersIgnoreCtrlC`` around its
    launch only): a Ctrl-C while it is still importing Python reaches the parent alone."""

    @staticmethod
    def _Popen(process_obj):
        with WorkersIgnoreCtrlC():
            return multiprocessing.context.SpawnProcess._Popen(process_obj)


class _WorkerContext(multiprocessing.context.SpawnContext):
    # spawn, not fork: forking a process that holds Drake's and torch's threads is unsafe.
    Process = _WorkerProcess


class _Pool:
    """A local process pool whose workers start as soon as it is made (submitting spawns them
    in Python 3.11), each with Ctrl-C ignored. A Ctrl-C inside multiprocessing's bookkeeping
    left half-made objects that printed tracebacks at exit, so this process takes it after
    they are started."""

    def __init__(self, function, jobs, workers: int):
        self.jobs = jobs
        with InterruptsDeferred():
            self.executor = ProcessPoolExecutor(
                max_workers=min(workers, max(len(jobs), 1)), mp_context=_WorkerContext(),
                initializer=_OneThreadPerWorker)
            try:
                self.pending = {self.executor.submit(_Call, function, job): index
                                for index, job in enumerate(jobs)}
            except BaseException:
                self.End()
                raise
        # The workers by pid, kept here: a broken pool clears its own list.
        self.workers = dict(self.executor._processes or {})

    def Outcomes(self) -> Iterator[tuple[Any, tuple[bool, Any]]]:
        unfinished = dict(enumerate(self.jobs))
        try:
            while self.pending:
                self.workers.update(self.executor._processes or {})
                finished, _ = wait(self.pending, return_when=FIRST_COMPLETED)
                for future in finished:
                    outcome = future.result()  # BrokenProcessPool when a worker died.
                    job = unfinished.pop(self.pending.pop(future))
                    yield job, outcome
        except BrokenProcessPool:
            # A worker died (killed, out of memory, a crash in native code): the pool cannot
            # go on. Every finished run is kept by the caller; the others are named.
            self.End()
            ended = [p for p in self.workers.values() if p.exitcode not in (None, 0)]
            # The pool ends the other workers with SIGTERM once one has died: name that one.
            died = ", ".join(f"{p.pid} ({_ExitDescription(p.exitcode)})" for p in (
                [p for p in ended if p.exitcode != -signal.SIGTERM] or ended))
            for job in unfinished.values():
                yield job, (False, f"not finished: worker process {died or '(unknown)'} died "
                                   "while the pool was running it or before it started; the "
                                   "same command runs it again")
            return
        self.executor.shutdown(wait=True)

    def End(self) -> None:
        """Ctrl-C (or the caller stopped): cancels what has not started and ends the runs in
        progress instead of waiting for them (10 s each at most); what finished is kept by the
        caller (a study resumes from it). A second Ctrl-C exits at once; the workers then end
        with this process (``_EndWithTheStudy``)."""
        with InterruptsDeferred():
            self.workers.update(self.executor._processes or {})
            processes = [p for p in self.workers.values() if p.exitcode is None]
            manager = self.executor._executor_manager_thread  # shutdown() forgets it.
            self.executor.shutdown(wait=False, cancel_futures=True)
            for process in processes:
                process.terminate()
            for process in processes:
                process.join(timeout=10)
            # Its manager thread closes the pool's wake-up pipe as it ends; Python 3.11's exit
            # hook writes to that pipe without a lock, and a close between its check and its
            # write printed an OSError traceback at exit: let the thread end first.
            if manager is not None:
                manager.join(timeout=10)


def _ExitDescription(exitcode: int | None) -> str:
    if exitcode is None:
        return "still running"
    if exitcode < 0:
        name = SignalName(-exitcode)
        hint = ": the out-of-memory killer, or a kill -9" if name == "SIGKILL" else ""
        return f"killed by {name}{hint}"
    return f"exit status {exitcode}"


def _RunOnRay(function, jobs, address, workers) -> Iterator[tuple[Any, tuple[bool, Any]]]:
    try:
        # Lazy: optional: Ray only for --ray.
        import ray
    except ImportError as e:
        raise StudyError("--ray needs Ray: pip install 'mirage-drake[ray]' (or pip install "
                         "ray), or use --workers N for a local process pool.") from e
    started_here = not ray.is_initialized()
    if started_here:
        try:
            # Ray's processes start with Ctrl-C ignored: this process decides (as for a pool).
            with WorkersIgnoreCtrlC():
                if address == "auto":
                    # "auto": a fresh local cluster (Ray's own "auto" would only connect).
                    ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
                else:
                    ray.init(address=address, log_to_driver=False)
        except Exception as e:  # noqa: BLE001 - Ray raises many types for a bad address.
            raise StudyError(f"Could not start or reach the Ray cluster {address!r}: {e}. "
                             "Check the address (ray status on the head node) or use --ray "
                             "auto for a local one.") from e
    try:
        remote = ray.remote(num_cpus=1)(_RayCall)
        pending = {remote.remote(function, job): job for job in jobs}
        while pending:
            finished, _ = ray.wait(list(pending), num_returns=1)
            for ref in finished:
                yield pending.pop(ref), ray.get(ref)
    finally:
        if started_here:
            ray.shutdown()


def _RayCall(function, job):
    _OneThreadPerWorker()
    return _Call(function, job)
