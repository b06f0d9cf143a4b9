"""ContactWorker: the multi-rate contact point estimation on a thread of its own, beside the
control loop (the paper runs it on the GPU, apart from the 200 Hz controller).

Determinism: a job submitted in control period ``k`` (the configuration ``q_k``, measured
against the filtered frames handed over before it) is collected in period ``k + 1``: the
controller uses the contact point estimated one control period earlier (5 ms of latency; the
runner carries the points to the current configuration with their links). The main loop waits
for the worker when it is late, so results never depend on the host's speed, only the wall time
does; ``threaded=False`` runs each job in the caller's thread when it is submitted, with the
same latency and the same results.

The worker owns its :class:`~coexist.depth.localizer.ContactLocalizer` (and that localizer's
robot model, whose kinematics buffers are not shared with the main loop): once handed over,
nothing else may call it.
"""

from __future__ import annotations

import queue
import threading
from typing import Any, NamedTuple

import numpy as np

from coexist.depth.filter import FilteredFrame
from coexist.depth.localizer import ContactLocalizer, Localization
from coexist.errors import InputError, SimulationError


class WorkerResult(NamedTuple):
    """One collected job."""

    t: float  # simulated time of the configuration it was estimated at [s]
    localization: Localization


class _Job:
    __slots__ = ("t", "q", "result", "error", "done")

    def __init__(self, t: float, q: np.ndarray) -> None:
        self.t, self.q = t, q
        self.result: Localization | None = None
        self.error: BaseException | None = None
        self.done = threading.Event()

    def run(self, localizer: ContactLocalizer) -> None:
        try:
            self.result = localizer.update(self.q)
        except BaseException as exc:  # reported to the main thread at collect()
            self.error = exc
        finally:
            self.done.set()


class ContactWorker:
    """Runs :meth:`ContactLocalizer.update` one control period behind the control loop.

    Args:
        localizer: the localizer it owns from now on (warm it up before, if needed).
        threaded: on a thread of its own (the default), else in the caller's thread at
            :meth:`submit` (the same results, no parallelism).

    Per control period: :meth:`hand_over` each newly filtered frame, :meth:`collect` the job
    of the previous period, :meth:`submit` the next one.
    """

    def __init__(self, localizer: ContactLocalizer, threaded: bool = True) -> None:
        if not isinstance(localizer, ContactLocalizer):
            raise InputError(f"expected a ContactLocalizer, got {type(localizer).__name__}")
        self.localizer = localizer
        self.threaded = bool(threaded)
        self._pending: _Job | None = None
        self._cameras: set[str] = set()
        self._queue: queue.Queue[Any] = queue.Queue()
        self._thread: threading.Thread | None = None
        if self.threaded:
            self._thread = threading.Thread(target=self._work, name="coexist-contact", daemon=True)
            self._thread.start()

    @property
    def has_frames(self) -> bool:
        """Whether a filtered frame was handed over (a job has something to measure against)."""
        return bool(self._cameras)

    def _work(self) -> None:
        while True:
            item = self._queue.get()
            if item is None:
                return
            if isinstance(item, FilteredFrame):
                self.localizer.set_filtered(item)
            else:
                item.run(self.localizer)

    def hand_over(self, filtered: FilteredFrame) -> None:
        """Use ``filtered`` as its camera's last frame for the jobs submitted from now on."""
        if not isinstance(filtered, FilteredFrame):
            raise InputError(f"expected a FilteredFrame, got {type(filtered).__name__}")
        self._cameras.add(filtered.camera.name)
        if self.threaded:
            self._queue.put(filtered)
        else:
            self.localizer.set_filtered(filtered)

    def submit(self, t: float, q: np.ndarray) -> None:
        """Estimate the contact points at configuration ``q`` [rad] (simulated time ``t`` [s])
        against the frames handed over so far; collect the result in the next period."""
        if self._pending is not None:
            raise SimulationError("a contact job is still pending: collect() it first")
        if not self._cameras:
            raise SimulationError("no filtered frame handed over yet: nothing to measure")
        job = _Job(float(t), np.array(q, dtype=float))
        self._pending = job
        if self.threaded:
            self._queue.put(job)
        else:
            job.run(self.localizer)

    def collect(self) -> WorkerResult | None:
        """The pending job's result, waiting for it if needed; None when none is pending.

        Raises:
            SimulationError: the job failed (the cause chained).
        """
        job, self._pending = self._pending, None
        if job is None:
            return None
        job.done.wait()
        if job.error is not None:
            raise SimulationError(f"contact worker failed: {job.error}") from job.error
        assert job.result is not None
        return WorkerResult(job.t, job.result)

    def close(self) -> None:
        """Stop the thread (a pending job is finished first)."""
        if self._thread is not None:
            self._queue.put(None)
            self._thread.join(timeout=10)
            self._thread = None

    def __enter__(self) -> ContactWorker:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
