"""Work done on a second core: one worker thread running jobs in order, a few ahead.

Arrow's casts, joins and Parquet encoding, the compiled float layout
(:mod:`mudeca.scenarios.io.float_text`) and file writes release the GIL, so
that a writer thread fed with the chunks' work overlaps the closed loop and the
fusion on the main thread.  :class:`Background` keeps at most ``depth`` jobs
queued (the memory of a few chunks); an exception raised by a job is raised
again, the same exception, by the next :meth:`~Background.submit` or by
:meth:`~Background.wait` -- the jobs after it are not run, and nothing waits on
a job that will never run.  ``MUDECA_IO_THREADS=0`` (:data:`THREADS_ENV`) runs
every job on the calling thread as it is submitted (a loaded machine, where a
second thread finds no free core, gains nothing from it).
"""

from __future__ import annotations

import os
from collections import deque
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any

__all__ = ["THREADS_ENV", "Background"]

#: Environment variable: ``0`` runs the jobs on the calling thread, as they are submitted.
THREADS_ENV = "MUDECA_IO_THREADS"


class Background:
    """Jobs run in order by one worker thread, at most ``depth`` of them pending.

    Use as a context manager: leaving it waits for the jobs (and raises the
    first job's exception); leaving it on an exception drops the jobs not
    started and waits for the running one.

    Parameters
    ----------
    depth : int
        Most jobs pending before :meth:`submit` waits for the oldest.
    """

    def __init__(self, depth: int = 2, name: str = "mudeca-io") -> None:
        inline = os.environ.get(THREADS_ENV, "1") == "0"
        self._pool = None if inline else ThreadPoolExecutor(max_workers=1,
                                                            thread_name_prefix=name)
        self._pending: deque[Future] = deque()
        self._depth = max(1, depth)
        self._failed = False

    def _run(self, fn: Callable[..., Any], args: tuple[Any, ...]) -> Any:
        if self._failed:  # a job before failed: its exception is the one raised
            return None
        try:
            return fn(*args)
        except BaseException:
            self._failed = True
            raise

    def submit(self, fn: Callable[..., Any], *args: Any) -> Future:
        """Queue ``fn(*args)``; first raise a finished job's exception, if any."""
        while self._pending and (self._pending[0].done() or len(self._pending) >= self._depth):
            self._pending.popleft().result()
        if self._pool is None:  # $MUDECA_IO_THREADS=0: run here and now
            fut: Future = Future()
            fut.set_result(fn(*args))
            return fut
        fut = self._pool.submit(self._run, fn, args)
        self._pending.append(fut)
        return fut

    def wait(self) -> None:
        """Wait for every job; raise the first exception of one."""
        while self._pending:
            self._pending.popleft().result()

    def close(self, cancel: bool = False) -> None:
        """Stop the worker (``cancel``: the jobs not started are dropped)."""
        if cancel:
            self._failed = True
            for f in self._pending:
                f.cancel()
            self._pending.clear()
        if self._pool is not None:
            self._pool.shutdown(wait=True)

    def __enter__(self) -> Background:
        return self

    def __exit__(self, exc_type: Any, *_: Any) -> None:
        if exc_type is not None:
            self.close(cancel=True)
            return
        try:
            self.wait()
        finally:
            self.close(cancel=True)
