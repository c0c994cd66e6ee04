"""Collecting a sweep's rows on the client as its Dask tasks complete: a task whose workers
died, a worker left for too long without a successor, a lost scheduler, an unfit worker and
Ctrl-C each end as rows or as a `SweepError` holding every row (see `collect`). On Ctrl-C
nothing more starts, the running tasks get a few seconds to finish, and the runs not done
are rows marked "not run".
"""

from __future__ import annotations

import asyncio
import queue
import threading
import time
from collections.abc import Callable
from concurrent.futures import CancelledError
from typing import TypeVar

from cosim.master.interrupt import INTERRUPTED

from .specs import (
    RunSpec,
    SchedulerLost,
    SweepError,
    SweepInterrupted,
    UnfitWorker,
    failed_rows,
    not_run_rows,
)

# Dask's timeouts: asyncio.TimeoutError, which is TimeoutError only from Python 3.11 on
TIMEOUTS = (TimeoutError, asyncio.TimeoutError)
POLL_SECONDS = 0.5  # between two looks at the cluster (also while futures keep coming)
# After Ctrl-C, the time the tasks running on workers get to finish (a batch of 32 runs
# of the native pair takes about 0.3 s, one run of the Python pair 0.1 s)
GRACE_SECONDS = 3.0
NOT_RUN_WORDS = "not run: the sweep was interrupted (Ctrl-C) before this run finished"
# The longest a question to the scheduler (or, through it, to the workers) may go without
# an answer: it takes milliseconds, seconds on a busy machine; one that never comes (a
# scheduler or a worker stuck or half gone) must not hold the sweep for ever
ANSWER_SECONDS = 30.0
# The longest wait of one fetch of a finished task's rows: they come in milliseconds,
# unless the worker holding them died meanwhile (or is stuck); after FETCH_TRIES such
# waits the task's runs go again, as for a result gone with its worker
FETCH_SECONDS = 5.0
FETCH_TRIES = 3
# After Ctrl-C, the least time a fetch of rows is given once the grace is over
FINAL_FETCH_SECONDS = 0.1

T = TypeVar("T")


def answered(call: Callable[[], T], question: str, seconds: float | None = None) -> T:
    """call() (a blocking call into Dask, most of which take no deadline) given `seconds`
    (default ANSWER_SECONDS) to return: its value, or its exception raised here;
    TimeoutError naming the question when it has not returned by then. The call goes on
    in a daemon thread of its own, which is left behind if it never returns."""
    seconds = ANSWER_SECONDS if seconds is None else seconds
    box: queue.Queue = queue.Queue(maxsize=1)

    def ask() -> None:
        try:
            box.put((True, call()))
        except BaseException as exc:  # noqa: BLE001 - handed over, raised in the caller
            box.put((False, exc))

    threading.Thread(target=ask, daemon=True, name=f"sweep question: {question}").start()
    try:
        ok, value = box.get(timeout=seconds)
    except queue.Empty:
        raise TimeoutError(f"{question}: no answer within {seconds:g} s") from None
    if not ok:
        raise value
    return value


def collect(client, futures: dict, where: str, progress: bool, worker_timeout: float,
            resubmit: Callable[[RunSpec], object] | None = None,
            on_rows: Callable[[list[dict]], None] | None = None) -> list[dict]:
    """The rows of the futures (each of the specs it maps to: a run, or a batch of runs) as
    they complete. A run whose workers died (KilledWorker) is a failed row; when no worker
    is left for worker_timeout s, the runs not done are; a lost scheduler raises SweepError
    with every row (the runs not done failed). resubmit(spec): a future of one run, for the
    runs of a batch whose workers died (None: the batch's rows fail). on_rows(rows): told
    of the rows as they come (resume.RowJournal writes them)."""
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=sum(len(b) for b in futures.values()), desc="sweep", unit="run")
    try:
        return _Collection(client, futures, where, worker_timeout, resubmit, bar,
                           on_rows).run()
    finally:
        if bar is not None:
            bar.close()


class _Collection:
    """The state of one `collect`: the rows so far and the futures still pending."""

    def __init__(self, client, futures: dict, where: str, worker_timeout: float,
                 resubmit: Callable[[RunSpec], object] | None, bar,
                 on_rows: Callable[[list[dict]], None] | None = None) -> None:
        self.client = client
        self.futures = futures
        self.where = where
        self.worker_timeout = worker_timeout
        self.resubmit = resubmit
        self.bar = bar
        self.on_rows = on_rows
        self.finished: queue.Queue = queue.Queue()
        for fut in futures:  # called in a thread of Dask's when the run ends, errs or is cancelled
            fut.add_done_callback(self.finished.put)
        self.rows: list[dict] = []
        self.pending = set(futures)
        # pending futures to take again at the next look at the cluster, once a worker is
        # there: those whose result went with their worker while none was there to run
        # them again (Dask's done-callback of a "lost" future fires at once, so waiting on
        # one would spin) and those whose rows were slow to come
        self.parked: set = set()
        self.fetches_timed_out: dict = {}  # future: how many fetches of its rows timed out
        self.alone_since: float | None = None
        self.progress_at = time.monotonic()  # when rows last came (or runs were sent again)

    def run(self) -> list[dict]:
        looked_at = time.monotonic()
        while self.pending:
            if INTERRUPTED.is_set():  # Ctrl-C: keep what is done, cancel the rest
                raise self.interrupted()
            try:
                fut = self.finished.get(timeout=POLL_SECONDS)
            except queue.Empty:
                fut = None
            if fut is not None and fut in self.pending:
                self.take(fut)
            # the cluster is looked at every POLL_SECONDS even while futures keep coming,
            # so that its deadlines hold all the same
            if self.pending and (fut is None or time.monotonic() - looked_at >= POLL_SECONDS):
                self.look_at_workers()
                looked_at = time.monotonic()
        return self.rows

    def lost(self, reason: str, kind: type[SweepError] = SchedulerLost,
             message: str | None = None) -> SweepError:
        """The error that stops the sweep, with every row: the runs not done fail with reason."""
        every = self.rows + [r for f in self.pending for r in failed_rows(self.futures[f], reason)]
        return kind(message or reason, sorted(every, key=lambda r: r["run"]))

    def interrupted(self) -> SweepInterrupted:
        """Ctrl-C: the tasks not started are cancelled, those running on a worker get
        GRACE_SECONDS to finish (their rows are kept), then the rest is cancelled; every
        run not done is a NOT_RUN row."""
        deadline = time.monotonic() + GRACE_SECONDS
        running = self.running_keys()
        waiting = {f for f in self.pending if f.key in running}
        ended = {f for f in self.pending if f.status == "finished"}
        self.cancel(self.pending - waiting - ended)  # before any fetch: nothing more starts
        self.take_finished(deadline)
        waiting &= self.pending  # a task that ended since it was running is taken already
        while waiting and time.monotonic() < deadline:
            try:
                fut = self.finished.get(timeout=max(0.0, deadline - time.monotonic()))
            except queue.Empty:
                break
            if fut in waiting and fut.status in ("finished", "error"):
                waiting.discard(fut)
                done = self.outcome(fut, deadline)
                if done is not None:  # None: its rows did not come; it stays not run
                    self.pending.discard(fut)
                    self.add(done)
        self.take_finished(deadline)
        self.cancel(self.pending)
        total = len(self.rows) + sum(len(self.futures[f]) for f in self.pending)
        left = [r for f in self.pending for r in not_run_rows(self.futures[f], NOT_RUN_WORDS)]
        return SweepInterrupted(f"sweep interrupted (Ctrl-C): {len(self.rows)} of {total} runs "
                                f"done, {len(left)} not run",
                                sorted(self.rows + left, key=lambda r: r["run"]))

    def take_finished(self, deadline: float) -> None:
        """After Ctrl-C: the rows of the pending futures that have finished (and not been
        taken yet), each fetch given until deadline (at least FINAL_FETCH_SECONDS)."""
        for fut in [f for f in self.pending if f.status == "finished"]:
            done = self.outcome(fut, deadline)
            if done is not None:
                self.pending.discard(fut)
                self.add(done)

    def running_keys(self) -> set:
        """The keys of the tasks the scheduler has given to workers (none if it cannot say)."""
        try:
            return {k for keys in answered(self.client.processing, "the scheduler's list of "
                                           "running tasks").values() for k in keys}
        except (OSError, *TIMEOUTS):
            return set()

    def cancel(self, futures) -> None:
        """Cancel those futures (quietly, if the scheduler is gone meanwhile)."""
        if futures and self.client.status == "running":
            try:
                self.client.cancel(list(futures))
            except (OSError, *TIMEOUTS):
                pass  # the scheduler is gone: nothing runs there any more

    def scheduler_lost(self, exc: BaseException) -> SweepError:
        return self.lost(f"lost {self.where} ({type(exc).__name__}: {exc})")

    def add(self, rows: list[dict]) -> None:
        self.rows += rows
        self.progress_at = time.monotonic()
        if self.on_rows is not None:
            self.on_rows(rows)
        if self.bar is not None:
            self.bar.update(len(rows))

    def take(self, fut) -> None:
        """The rows of a future that is done, unless it runs again."""
        done = self.outcome(fut)
        if done is None:
            return
        self.pending.discard(fut)
        self.add(done)
        self.alone_since = None

    def outcome(self, fut, deadline: float | None = None) -> list[dict] | None:
        """The rows of a future that has been done (since then Dask may have marked it lost
        or pending again): its own, or failed rows saying why; None when it is not done
        after all (see orphaned) or runs again (its worker died: on another worker, or
        split into its runs). deadline (after Ctrl-C): the rows' fetch is given until then
        (at least FINAL_FETCH_SECONDS), and a future without rows is None, never sent again
        (nor is a batch whose worker died)."""
        from distributed.scheduler import KilledWorker

        if fut.status in ("lost", "pending"):  # its result gone with its worker since
            return self.orphaned(fut) if deadline is None else None
        # rows take milliseconds to fetch; a wait for rows that do not come (their worker
        # died) must not add up over many futures
        wait = FETCH_SECONDS if deadline is None else \
            max(FINAL_FETCH_SECONDS, deadline - time.monotonic())
        try:
            done = fut.result(timeout=wait)
            return done if isinstance(done, list) else [done]
        except TIMEOUTS:
            if deadline is not None:
                return None
            tries = self.fetches_timed_out[fut] = self.fetches_timed_out.get(fut, 0) + 1
            if fut.status == "finished" and tries < FETCH_TRIES:  # slow, maybe not gone
                self.parked.add(fut)  # asked for again at the next look at the cluster
                return None
            return self.orphaned(fut)
        except CancelledError as exc:
            if self.client.status != "running":
                raise self.scheduler_lost(exc) from exc
            return failed_rows(self.futures[fut], f"cancelled: {exc}")
        except KilledWorker as exc:  # the workers running it died
            return self.killed(fut, exc, resend=deadline is None)
        except OSError as exc:  # fetching the row: the connection to the scheduler
            raise self.scheduler_lost(exc) from exc
        except Exception as exc:  # noqa: BLE001 - run_one keeps a run's own failures:
            # this is a worker that cannot run the sweep (UnfitWorker, or one that
            # cannot even load run_one), which would fail every run given to it
            self.client.cancel(list(self.pending))
            why = str(exc) if isinstance(exc, UnfitWorker) else f"{type(exc).__name__}: {exc}"
            raise self.lost(f"the sweep stopped: {why}", SweepError) from exc

    def orphaned(self, fut) -> None:
        """A future that was done but whose result went with its worker (Dask has marked
        it lost, or reset it while its rows were fetched, or FETCH_TRIES fetches timed out):
        while workers are there, its runs go again as new tasks, since Dask need not ever
        compute the old one again (waiting for it could last for ever). Otherwise it stays
        pending, parked: taken again at the first look at the cluster that finds a worker
        (so sent again then, or its rows taken if Dask has computed it again meanwhile);
        with no worker for worker_timeout, look_at_workers fails it with the rest."""
        if self.resubmit is not None and self.workers_now():
            self.again(fut)
        else:
            self.parked.add(fut)

    def killed(self, fut, exc: BaseException, resend: bool = True) -> list[dict] | None:
        """A task whose workers died: a batch runs again as its runs, one task each, so
        that only a run that kills its workers itself becomes a failed row (resend False,
        after Ctrl-C: None, the batch is not run)."""
        batch = self.futures[fut]
        if len(batch) == 1 or self.resubmit is None:
            return failed_rows(batch, f"KilledWorker: {exc}")
        if resend:
            self.again(fut)
        return None

    def again(self, fut) -> None:
        """The runs of a pending future sent again, one new task each (resubmit), and the
        future itself cancelled and no longer waited for."""
        self.pending.discard(fut)
        self.parked.discard(fut)
        self.fetches_timed_out.pop(fut, None)
        self.cancel([fut])
        for spec in self.futures[fut]:
            one = self.resubmit(spec)
            self.futures[one] = [spec]
            self.pending.add(one)
            one.add_done_callback(self.finished.put)
        self.progress_at = time.monotonic()

    def workers_now(self) -> int:
        """How many workers the scheduler has (SweepError with every row when it does not
        answer within ANSWER_SECONDS or the connection fails: it is lost)."""
        try:
            return len(answered(self.client.nthreads, "the scheduler's list of workers"))
        except (OSError, *TIMEOUTS) as exc:
            raise self.scheduler_lost(exc) from exc

    def stalled(self) -> None:
        """Workers there, no rows for worker_timeout s, and no task of any kind running on
        any worker: the pending tasks are lost in Dask's bookkeeping (processing on a worker
        that is gone, say) and would never complete; their runs go again as new tasks."""
        if self.resubmit is None or time.monotonic() - self.progress_at < self.worker_timeout:
            return
        try:
            running = answered(self.client.processing, "the scheduler's list of running tasks")
        except (OSError, *TIMEOUTS) as exc:
            raise self.scheduler_lost(exc) from exc
        if not any(running.values()):
            for fut in list(self.pending):
                self.again(fut)
        self.progress_at = time.monotonic()

    def look_at_workers(self) -> None:
        """Every POLL_SECONDS: a lost client stops the sweep; no worker for worker_timeout
        s fails the runs not done; with workers there, the parked futures are taken again
        and tasks that stalled go again."""
        if self.client.status != "running":
            raise self.lost(f"lost {self.where} (client {self.client.status})")
        n = self.workers_now()
        if n:
            self.alone_since = None
            for fut in self.parked & self.pending:
                self.finished.put(fut)
            self.parked = set()
            self.stalled()
        elif self.alone_since is None:
            self.alone_since = time.monotonic()
        elif time.monotonic() - self.alone_since > self.worker_timeout:
            reason = f"no worker on {self.where} for {self.worker_timeout:g} s"
            self.add([r for f in self.pending for r in failed_rows(self.futures[f], reason)])
            self.client.cancel(list(self.pending))
            self.pending = set()
            self.parked = set()
