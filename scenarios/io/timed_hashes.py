"""The keys of the rows seen so far, by time, the old ones on disk: the duplicate-row check of
a long table in bounded memory.

A row equal in every column to an earlier one has the earlier one's time, so
its key need only be looked for among the keys of rows with that time.
:class:`TimedHashes` keeps the keys in blocks of :data:`BLOCK_SECONDS` of
their rows' times (rows without a finite time in a block of their own); a
block that ends more than :data:`KEEP_SECONDS` before the time the table has
reached goes to a file.  A row is looked for in its own block only: in memory
for the rows of the last quarter hour or so, in the block's file for a row that
late (a table in time order has none).  The answer is the one a single set of
every key gives; the memory is that of the recent blocks, whatever the
table's length.
"""

from __future__ import annotations

import math
import os
import shutil
import tempfile
import weakref
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["BLOCK_SECONDS", "KEEP_SECONDS", "TimedHashes", "lookup_run"]

#: Length of a block of row times (s).
BLOCK_SECONDS = 120.0
#: Blocks that end more than this before the table's current time (s) go to disk.
KEEP_SECONDS = 900.0

Run = tuple[NDArray[np.uint64], NDArray[np.uint32], NDArray[np.uint32]]


def lookup_run(run: Run, h1: NDArray[np.uint64], h2: NDArray[np.uint32],
               out: NDArray[np.int64]) -> None:
    """Lower ``out`` (lines, -1: none) to the line of each key found in a sorted run."""
    a, b, ln = run
    lo = np.searchsorted(a, h1, "left")
    hi = np.searchsorted(a, h1, "right")
    for i in np.flatnonzero(hi > lo):  # only keys seen before (real duplicates)
        hit = np.flatnonzero(b[lo[i]:hi[i]] == h2[i])
        if hit.size:
            v = int(ln[lo[i] + hit[0]])
            out[i] = v if out[i] < 0 else min(out[i], v)


class TimedHashes:
    """A set of 96-bit row keys with the line where each was first seen, by the row's time.

    ``make`` makes the set of one block in memory (a
    :class:`~mudeca.scenarios.io.plot_chunks.SeenHashes`: ``add``, ``lookup``
    and ``runs``).
    """

    def __init__(self, make: Any) -> None:
        self._make = make
        self._mem: dict[float | None, Any] = {}  # block start (None: no finite time) -> keys
        self._disk: dict[float, list[tuple[int, int]]] = {}  # block start -> (first, count)
        self._folder: str | None = None
        self._files: dict[str, Any] = {}
        self._written = 0
        self._cleanup: Any = None
        self._now = -math.inf  # about where the table has got to (s)

    @staticmethod
    def _blocks(t: NDArray[np.float64]) -> list[tuple[float | None, NDArray[np.int64]]]:
        fin = np.isfinite(t)
        out: list[tuple[float | None, NDArray[np.int64]]] = []
        if (~fin).any():
            out.append((None, np.flatnonzero(~fin)))
        if fin.any():
            idx = np.flatnonzero(fin)
            blk = np.floor(t[idx] / BLOCK_SECONDS)
            u, inv = np.unique(blk, return_inverse=True)
            order = np.argsort(inv, kind="stable")
            cuts = np.cumsum(np.bincount(inv, minlength=u.size))[:-1]
            out += [(float(b), rows) for b, rows in
                    zip(u.tolist(), np.split(idx[order], cuts), strict=True)]
        return out

    def lookup(self, h1: NDArray[np.uint64], h2: NDArray[np.uint32],
               t: NDArray[np.float64]) -> NDArray[np.int64]:
        """The line where each key was first seen (-1: never); ``t`` the rows' times."""
        out = np.full(len(h1), -1, dtype=np.int64)
        for blk, rows in self._blocks(t):
            found = np.full(rows.size, -1, dtype=np.int64)
            if blk in self._mem:
                found = self._mem[blk].lookup(h1[rows], h2[rows])
            for start, n in self._disk.get(blk, []) if blk is not None else []:
                lookup_run(self._run(start, n), h1[rows], h2[rows], found)
            out[rows] = found
        return out

    def add(self, h1: NDArray[np.uint64], h2: NDArray[np.uint32], line: NDArray[np.int64],
            t: NDArray[np.float64]) -> None:
        """Remember new keys (not seen before), their lines and their rows' times."""
        for blk, rows in self._blocks(t):
            if blk not in self._mem:
                self._mem[blk] = self._make()
            self._mem[blk].add(h1[rows], h2[rows], line[rows])
        fin = t[np.isfinite(t)]
        if fin.size:  # the middle of the chunk: one far-off time does not move it
            self._now = max(self._now, float(np.median(fin)))
        old = [b for b in self._mem if b is not None
               and b + BLOCK_SECONDS < self._now - KEEP_SECONDS]
        for b in old:
            self._to_disk(b, self._mem.pop(b))

    def _to_disk(self, blk: float, keys: Any) -> None:
        runs = keys.runs()
        if not runs:
            return
        if self._folder is None:
            self._folder = tempfile.mkdtemp(prefix="mudeca-rows-")
            self._files = {c: open(os.path.join(self._folder, c), "wb")  # noqa: SIM115
                           for c in _DTYPES}
            self._cleanup = weakref.finalize(self, _remove, self._folder, self._files)
        h1, h2, ln = (np.concatenate(x) for x in zip(*runs, strict=True))
        o = np.lexsort((h2, h1))
        for c, v in (("h1", h1[o]), ("h2", h2[o]), ("ln", ln[o])):
            self._files[c].write(np.ascontiguousarray(v, dtype=_DTYPES[c]).tobytes())
            self._files[c].flush()
        self._disk.setdefault(blk, []).append((self._written, len(o)))
        self._written += len(o)

    def _run(self, start: int, n: int) -> Run:
        """A run of keys on disk (mapped: only the pages a look-up reads are read)."""
        assert self._folder is not None
        return tuple(np.memmap(os.path.join(self._folder, c), dtype=dt, mode="r",
                               offset=start * np.dtype(dt).itemsize, shape=(n,))
                     for c, dt in _DTYPES.items())  # type: ignore[return-value]

    def close(self) -> None:
        """Remove the files."""
        if self._cleanup is not None:
            self._cleanup()


_DTYPES = {"h1": np.uint64, "h2": np.uint32, "ln": np.uint32}


def _remove(folder: str, files: dict[str, Any]) -> None:
    for f in files.values():
        f.close()
    shutil.rmtree(folder, ignore_errors=True)
