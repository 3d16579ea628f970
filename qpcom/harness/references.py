"""The reference regions of a comparison: loaded, or built announced, timed and in parallel.

:func:`reference_regions` first loads every region it can
(:func:`qpcom.region.reference.load_cached`: the cache, or a region shipped with the
package). Whatever is left to build is announced on the progress stream before any build
starts, with an estimate (:func:`estimate_seconds`), then built: in worker processes
(:class:`concurrent.futures.ProcessPoolExecutor`, the ``spawn`` start method) when more
than one region is to be built and more than one core is free, else one after the other
in this process. Each build is the same call of
:func:`qpcom.region.reference.reference_region` either way (seeded, BLAS pinned to one
thread), so the regions are the same bit for bit.

While building, the stream gets a status line: on a terminal one line rewritten twice a
second (regions built out of the total, elapsed time, time left by the estimate, the
estimate rescaled by how long the finished builds took against theirs); on
anything else (a file, a pipe) one line every :data:`TICK_SECONDS` seconds and one when
each region is done. The total is the number of regions to build and never changes.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import pickle
import signal
import threading
import time
import warnings
from collections.abc import Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from typing import IO, Any

from qpcom.errors import SolverError
from qpcom.region.raster import ReferenceRegion
from qpcom.region.reference import load_cached, reference_region
from qpcom.scenarios import Scenario

__all__ = [
    "BUILD_SECONDS",
    "BUILD_RESOLUTION",
    "SECONDS_PER_JOINT",
    "TICK_SECONDS",
    "estimate_seconds",
    "free_cores",
    "reference_regions",
]

BUILD_RESOLUTION = 200
"""The resolution :data:`BUILD_SECONDS` were measured at."""
BUILD_SECONDS = {"arm3": 36.0, "arm20": 317.0, "arm20-fixed-end": 490.0}
"""Wall time [s] of one build of each named scenario's reference at
:data:`BUILD_RESOLUTION` with the default samples on the project's two-core machine
(``docs/harness.md``: where each number comes from and how to measure it again)."""
SECONDS_PER_JOINT = 16.0
"""Estimate [s per joint at :data:`BUILD_RESOLUTION`] for scenarios not in
:data:`BUILD_SECONDS` (arm3: 12, arm20: 16)."""
TICK_SECONDS = 10.0
"""Interval of the status lines on a stream that is not a terminal [s]."""
_TTY_TICK = 0.5

_LOAD_KEYS = ("resolution", "samples", "seed", "cache_dir", "check_goals")


def estimate_seconds(sc: Scenario, resolution: int | None) -> float:
    """Estimated build time [s] of ``sc``'s reference at ``resolution`` (None: the default).

    ``t = t₂₀₀ · (resolution / 200)²`` (the build's cost is dominated by the pixels it
    proves and polishes), ``t₂₀₀`` from :data:`BUILD_SECONDS`, else
    :data:`SECONDS_PER_JOINT` times the number of joints.
    """
    base = BUILD_SECONDS.get(sc.name, SECONDS_PER_JOINT * sc.model.n)
    r = BUILD_RESOLUTION if resolution is None else resolution
    return base * (r / BUILD_RESOLUTION) ** 2


def free_cores() -> int:
    """Cores this process may run on (its CPU affinity), at least 1."""
    try:
        return max(len(os.sched_getaffinity(0)), 1)
    except AttributeError:  # platforms without sched_getaffinity
        return max(os.cpu_count() or 1, 1)


def _duration(seconds: float) -> str:
    s = int(round(max(seconds, 0.0)))
    return f"{s} s" if s < 90 else f"{s // 60} min {s % 60:02d} s"


def _makespan(estimates: Sequence[float], workers: int) -> float:
    """Estimated wall time of ``estimates`` on ``workers`` processes, longest first."""
    ends = [0.0] * max(workers, 1)
    for t in sorted(estimates, reverse=True):
        i = ends.index(min(ends))
        ends[i] += t
    return max(ends)


class _Status:
    """The status line of the builds: fixed total, elapsed time, time left by the estimate."""

    def __init__(self, names: Sequence[str], planned: float, stream: IO[str]):
        self.total = len(names)
        self.running = list(names)
        self.planned = planned
        self.actual = 0.0
        self.estimated = 0.0
        self.stream = stream
        self.tty = bool(stream.isatty())
        self.t0 = time.perf_counter()
        self.lock = threading.Lock()
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._tick, daemon=True)

    def line(self) -> str:
        elapsed = time.perf_counter() - self.t0
        # the plan rescaled by how the finished builds compared with their estimates
        ratio = self.actual / self.estimated if self.estimated > 0 else 1.0
        left = self.planned * ratio - elapsed
        eta = f"about {_duration(left)} left" if left > 0 else "longer than estimated"
        return (
            f"references: {self.total - len(self.running)}/{self.total} built, "
            f"{_duration(elapsed)} elapsed, {eta} (building {', '.join(self.running)})"
        )

    def _write(self, text: str, *, final: bool = False) -> None:
        with self.lock:
            if self.tty:
                self.stream.write("\r" + text[:118].ljust(118) + ("\n" if final else ""))
            else:
                self.stream.write(text + "\n")
            self.stream.flush()

    def _tick(self) -> None:
        while not self.stop.wait(_TTY_TICK if self.tty else TICK_SECONDS):
            if self.running:
                self._write(self.line())

    def __enter__(self) -> _Status:
        self.thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop.set()
        self.thread.join()
        if self.tty and exc[0] is not None:
            with self.lock:
                self.stream.write("\n")

    def done(self, name: str, seconds: float, estimate: float, failed: str | None) -> None:
        self.running.remove(name)
        self.actual += seconds
        self.estimated += estimate
        what = f"failed ({failed})" if failed else "built"
        self._write(
            f"reference {name} {what} in {_duration(seconds)} (estimated {_duration(estimate)}); "
            f"{self.total - len(self.running)}/{self.total} done",
            final=True,
        )


def _worker_start(formatwarning: Any) -> None:
    """Worker initializer: Ctrl-C is the parent's to handle; warnings print as the parent's.

    A worker starts with SIGINT blocked (the parent's mask while it spawns): ignored
    here, then unblocked, so a Ctrl-C during its start-up is dropped without a traceback.
    ``formatwarning`` is the parent's :func:`warnings.formatwarning` (the command line's
    one-line form, for one), which a spawned process does not inherit (``None``: one that
    cannot be pickled, Python's own then).
    """
    if formatwarning is not None:
        warnings.formatwarning = formatwarning
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})


def _picklable(obj: Any) -> Any:
    """Return ``obj`` if it can be sent to a spawned process, else ``None``."""
    try:
        pickle.dumps(obj)
    except Exception:  # noqa: BLE001 - whatever pickling raises: not sendable
        return None
    return obj


@contextlib.contextmanager
def _sigint_held() -> Iterator[None]:
    """Hold a Ctrl-C while worker processes start, then interrupt with it.

    SIGINT is blocked in this thread, so the workers spawned here inherit it blocked
    (:func:`_worker_start` ignores it before unblocking it): a Ctrl-C at their start-up
    prints no traceback in them. One that reaches this process meanwhile (through another
    thread, which does not block it) is recorded and sent again once the workers are
    started and the previous handler is back (Python's default raises
    ``KeyboardInterrupt``), never lost; one that this process ignored stays ignored.
    """
    main = threading.current_thread() is threading.main_thread()
    hits: list[int] = []
    previous = signal.getsignal(signal.SIGINT)
    ignored = previous is signal.SIG_IGN  # a Ctrl-C this process ignores stays ignored
    if main and not ignored:
        signal.signal(signal.SIGINT, lambda signum, frame: hits.append(signum))
    mask = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, mask)
        if main and not ignored:
            # (getsignal gives None for a handler set outside Python: Python's default
            # stands in for it)
            signal.signal(
                signal.SIGINT, signal.default_int_handler if previous is None else previous
            )
    if hits:  # delivered again, to the handler this process had (a KeyboardInterrupt
        # with Python's default)
        signal.raise_signal(signal.SIGINT)


def _build(sc: Scenario, kw: dict[str, Any]) -> tuple[ReferenceRegion | None, str | None, float]:
    """Build one region (in a worker or here): the region or the failure, and the time [s]."""
    t0 = time.perf_counter()
    try:
        return reference_region(sc, refresh=True, **kw), None, time.perf_counter() - t0
    except SolverError as e:
        return None, str(e), time.perf_counter() - t0


def reference_regions(
    scenarios: Sequence[Scenario],
    *,
    resolution: int | None = None,
    cache_dir=None,
    options: dict[str, Any] | None = None,
    stream: IO[str] | None = None,
    jobs: int | None = None,
) -> dict[str, ReferenceRegion | str]:
    """Load or build the reference region of each scenario.

    Parameters
    ----------
    scenarios : the border scenarios.
    resolution, cache_dir, options : keywords of
        :func:`qpcom.region.reference.reference_region` (``options`` e.g.
        ``{"samples": 5000}``; ``{"refresh": True}`` rebuilds even what is cached).
    stream : text stream for the announcement and the status lines (None: silent).
    jobs : worker processes for the builds; default :func:`free_cores`; 1 builds here.

    Returns
    -------
    dict
        Scenario name -> its :class:`~qpcom.region.raster.ReferenceRegion`, or the
        message of the :class:`~qpcom.errors.SolverError` its build raised.
    """
    opts = dict(options or {})
    refresh = bool(opts.pop("refresh", False))
    kw: dict[str, Any] = {"cache_dir": cache_dir, **opts}
    if resolution is not None:
        kw["resolution"] = resolution
    out: dict[str, ReferenceRegion | str] = {}
    todo: list[Scenario] = []
    for sc in scenarios:
        region = None if refresh else load_cached(sc, **{k: kw[k] for k in _LOAD_KEYS if k in kw})
        if region is None:
            todo.append(sc)
        else:
            out[sc.name] = region
    if not todo:
        return out
    estimate = {sc.name: estimate_seconds(sc, resolution) for sc in todo}
    workers = min(len(todo), free_cores() if jobs is None else max(int(jobs), 1))
    planned = _makespan(list(estimate.values()), workers)
    if stream is not None:
        each = ", ".join(f"{n} ~{_duration(t)}" for n, t in estimate.items())
        how = f"{workers} processes in parallel" if workers > 1 else "one at a time"
        stream.write(
            f"qpcom compare: building {len(todo)} reference region(s) not in the cache "
            f"({each}; estimated {_duration(planned)} in all, {how}); later runs load them\n"
        )
        stream.flush()
    status = _Status([sc.name for sc in todo], planned, stream) if stream is not None else None
    results = _run(todo, kw, workers, status, estimate)
    for sc in scenarios:
        if sc.name not in out:
            region, failed, _ = results[sc.name]
            out[sc.name] = region if region is not None else str(failed)
    return out


def _run(
    todo: Sequence[Scenario],
    kw: dict[str, Any],
    workers: int,
    status: _Status | None,
    estimate: dict[str, float],
) -> dict[str, tuple[ReferenceRegion | None, str | None, float]]:
    results: dict[str, tuple[ReferenceRegion | None, str | None, float]] = {}

    def finished(name: str, res: tuple[ReferenceRegion | None, str | None, float]) -> None:
        results[name] = res
        if status is not None:
            status.done(name, res[2], estimate[name], res[1])

    with status if status is not None else contextlib.nullcontext():
        if workers <= 1:
            for sc in todo:
                finished(sc.name, _build(sc, kw))
            return results
        order = sorted(todo, key=lambda s: -estimate[s.name])
        before = set(multiprocessing.active_children())
        pool = ProcessPoolExecutor(
            max_workers=workers,
            mp_context=multiprocessing.get_context("spawn"),
            initializer=_worker_start,
            initargs=(_picklable(warnings.formatwarning),),
        )
        futures: dict[Future, str] = {}
        try:
            with _sigint_held():  # the workers start here
                for sc in order:
                    futures[pool.submit(_build, sc, kw)] = sc.name
            pending = set(futures)
            while pending:
                done, pending = wait(pending, return_when=FIRST_COMPLETED)
                for f in done:
                    finished(futures[f], f.result())
        except BaseException:
            for proc in set(multiprocessing.active_children()) - before:
                proc.terminate()
            pool.shutdown(wait=False, cancel_futures=True)
            raise
        pool.shutdown()
    return results
