"""The checks of a plots table that span chunks, for a table read chunk by chunk.

:func:`mudeca.scenarios.io.plots.read_plots` checks a whole table at once.  A
table read in chunks (:mod:`mudeca.scenarios.io.plot_stream`) is validated one
chunk at a time by the same code; what one chunk cannot tell alone goes
through a :class:`ChunkChecks`, which remembers the earlier chunks:

- a ``plot_id`` seen in an earlier chunk, and a row equal in every column to a
  row of an earlier chunk (:meth:`ChunkChecks.earlier_plot_ids`,
  :meth:`ChunkChecks.earlier_rows`): rows by a 96-bit hash (two 64-bit
  hashes with different keys, one cut to 32 bits: a false match among 10^9
  rows has odds of about 10^-11), whole-number ids by their value, other ids
  by the hash; 16 bytes per distinct ``plot_id`` (ids counting up one by one
  on consecutive lines, the usual case, cost nothing) and per distinct row of
  the last quarter hour or so of the table's time (the rows' keys by their
  time, the older ones on disk: :mod:`~mudeca.scenarios.io.timed_hashes`);
  numbers compare as numbers whatever type a chunk inferred (``7`` in one
  chunk equals ``7.0`` in another), text as text;
- the codes of an ``--associate-by`` label (:meth:`ChunkChecks.label_codes`),
  numbered in order of first appearance over the whole file;
- the file-level checks, run by :meth:`ChunkChecks.finish` once the last chunk
  is read: no data rows, every row rejected, elevations on a 2-D sensor's
  plots (one warning per sensor, counted over the file).

The epochs of the time column are checked on the plots in time order
(:class:`mudeca.scenarios.io.time_batches.TimeBatcher`).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from mudeca.scenarios.io.errors import InputError
from mudeca.scenarios.io.plot_checks import elevation_on_2d
from mudeca.scenarios.io.timed_hashes import TimedHashes, lookup_run

__all__ = ["ChunkChecks", "IdRanges", "SeenHashes"]

_KEYS = ("mudeca-chunks-k1", "mudeca-chunks-k2")  # 16 characters each (pandas' hash key)
#: pandas copies a frame's columns before changing them (pandas 3): a shallow copy is a snapshot.
_COPY_ON_WRITE = int(pd.__version__.split(".")[0]) >= 3


class SeenHashes:
    """A set of 96-bit keys (a 64-bit and a 32-bit part) with the line where each was first seen.

    Kept as a few sorted runs whose sizes grow geometrically up to
    :attr:`MAX_RUN` keys, so that adding ``n`` keys in chunks costs
    ``O(n log n)`` and a look-up ``O(log n)`` per run; 16 bytes per key.
    """

    #: Runs stop merging at this many keys (bounds the copy a merge makes).
    MAX_RUN = 1 << 22

    def __init__(self) -> None:
        self._runs: list[tuple[NDArray[np.uint64], NDArray[np.uint32], NDArray[np.uint32]]] = []

    def __len__(self) -> int:
        return sum(len(r[0]) for r in self._runs)

    def lookup(self, h1: NDArray[np.uint64], h2: NDArray[np.uint32]) -> NDArray[np.int64]:
        """The line where each key was first seen (-1: never)."""
        out = np.full(len(h1), -1, dtype=np.int64)
        for run in self._runs:
            lookup_run(run, h1, h2, out)
        return out

    def runs(self) -> list[tuple[NDArray[np.uint64], NDArray[np.uint32], NDArray[np.uint32]]]:
        """The sorted runs of keys, second parts and lines."""
        return list(self._runs)

    def add(self, h1: NDArray[np.uint64], h2: NDArray[np.uint32], line: NDArray[np.int64]) -> None:
        """Remember new keys (not seen before) and their lines."""
        if len(h1) == 0:
            return
        o = np.lexsort((h2, h1))
        self._runs.append((h1[o], h2[o].astype(np.uint32), line[o].astype(np.uint32)))
        while (len(self._runs) > 1 and len(self._runs[-2][0]) <= 2 * len(self._runs[-1][0])
               and len(self._runs[-2][0]) + len(self._runs[-1][0]) <= self.MAX_RUN):
            a, b = self._runs.pop(), self._runs.pop()
            h1m, h2m, lm = (np.concatenate((x, y)) for x, y in zip(a, b, strict=True))
            o = np.lexsort((h2m, h1m))
            self._runs.append((h1m[o], h2m[o], lm[o]))


class IdRanges:
    """Runs of consecutive whole-number ids on consecutive lines: ``O(1)`` memory per run.

    Ids are usually ``0, 1, 2, ...`` (``mudeca simulate``, ``mudeca convert``):
    a chunk of such ids is kept as ``(first id, last id, first line)`` instead of
    one key per row.  The runs never overlap (an id seen twice is an error).
    """

    def __init__(self) -> None:
        self._a = np.zeros(0, np.int64)
        self._b = np.zeros(0, np.int64)
        self._line = np.zeros(0, np.int64)

    def lookup(self, ids: NDArray[np.int64]) -> NDArray[np.int64]:
        """The line where each id was seen (-1: never)."""
        if not self._a.size:
            return np.full(len(ids), -1, dtype=np.int64)
        k = np.searchsorted(self._a, ids, "right") - 1
        kk = np.clip(k, 0, None)
        hit = (k >= 0) & (ids <= self._b[kk])
        return np.where(hit, self._line[kk] + (ids - self._a[kk]), -1)

    def add(self, a: int, b: int, line: int) -> None:
        """Remember the ids ``a..b`` on the lines from ``line`` on."""
        k = int(np.searchsorted(self._a, a))
        if k and self._b[k - 1] + 1 == a and self._line[k - 1] + (a - self._a[k - 1]) == line:
            self._b[k - 1] = b  # the run goes on
            return
        self._a = np.insert(self._a, k, a)
        self._b = np.insert(self._b, k, b)
        self._line = np.insert(self._line, k, line)


def _normalised(s: pd.Series) -> pd.Series:
    """A column in a form whose hash does not depend on the type one chunk inferred."""
    if pd.api.types.is_bool_dtype(s.dtype):
        return s.astype(object).astype(str)
    if pd.api.types.is_numeric_dtype(s.dtype) and not pd.api.types.is_complex_dtype(s.dtype):
        return pd.Series(s.to_numpy(dtype=float, na_value=np.nan), index=s.index)
    out = s.astype(object)
    return out.where(out.isna(), out.astype(str))


def _hashes(frame: pd.DataFrame) -> tuple[NDArray[np.uint64], NDArray[np.uint32]]:
    """A 96-bit key of each row: two 64-bit hashes with different keys, the second cut to 32."""
    norm = pd.DataFrame({k: _normalised(frame[c]) for k, c in enumerate(frame.columns)})
    try:
        h = [pd.util.hash_pandas_object(norm, index=False, hash_key=k).to_numpy() for k in _KEYS]
    except TypeError:  # unhashable cells (lists in a Parquet column): their text
        norm = norm.astype(str)
        h = [pd.util.hash_pandas_object(norm, index=False, hash_key=k).to_numpy() for k in _KEYS]
    return h[0], (h[1] >> np.uint64(32)).astype(np.uint32)


def _id_keys(pid: pd.Series) -> tuple[NDArray[np.uint64], NDArray[np.uint32]]:
    """Keys of ``plot_id`` values: whole numbers exactly (their value), others hashed."""
    n = len(pid)
    whole = np.zeros(n, dtype=bool)
    ints = np.zeros(n, dtype=np.int64)
    if pd.api.types.is_numeric_dtype(pid.dtype) and not pd.api.types.is_bool_dtype(pid.dtype):
        if pd.api.types.is_integer_dtype(pid.dtype) and not pid.isna().any():
            return pid.to_numpy(dtype=np.int64).view(np.uint64), np.zeros(n, np.uint32)
        v = pid.to_numpy(dtype=float, na_value=np.nan)
        with np.errstate(invalid="ignore"):
            whole = np.isfinite(v) & (v == np.round(v)) & (np.abs(v) < 2.0**63)
        ints[whole] = v[whole].astype(np.int64)
        if whole.all():
            return ints.view(np.uint64), np.zeros(n, np.uint32)
    h1, h2 = _hashes(pd.DataFrame({"plot_id": pid}))
    # a hashed id's second part is odd: never the key of a whole number (second part 0)
    return (np.where(whole, ints.view(np.uint64), h1),
            np.where(whole, np.uint32(0), h2 | np.uint32(1)).astype(np.uint32))


class ChunkChecks:
    """What the earlier chunks of one table leave for the later ones to check.

    Parameters
    ----------
    src : str
        The file, for messages.
    sensor_ids : sequence of str
        The sensors file's ids (for the 2-D elevation warning).
    """

    def __init__(self, src: str, sensor_ids: Sequence[str]) -> None:
        self.src = src
        self.sensor_ids = list(sensor_ids)
        self.rows = 0
        self.n_rejected = 0
        self.first_rejected: dict[str, Any] | None = None
        self._rows = TimedHashes(SeenHashes)
        self._first: tuple[pd.DataFrame, NDArray[np.bool_], NDArray[np.int64],
                           NDArray[np.float64]] | None = None
        self._row_chunks = 0
        self._pids = SeenHashes()
        self._id_runs = IdRanges()
        self._labels: dict[Any, int] = {}
        S = len(self.sensor_ids)
        self._elev_hits = np.zeros(S, dtype=np.int64)
        self._elev_2d = np.zeros(S, dtype=np.int64)

    def earlier_plot_ids(self, pid: pd.Series, missing: NDArray[np.bool_],
                         dup_here: NDArray[np.bool_], line: NDArray[np.int64]
                         ) -> NDArray[np.int64]:
        """The line of an earlier chunk holding each row's ``plot_id`` (-1: none); remembers
        this chunk's first copies."""
        h1, h2 = _id_keys(pid)
        earlier = self._pids.lookup(h1, h2)
        whole = h2 == 0
        if whole.any():
            ids = h1.view(np.int64)
            in_run = self._id_runs.lookup(ids[whole])
            earlier[whole] = np.where(earlier[whole] < 0, in_run,
                                      np.where(in_run < 0, earlier[whole],
                                               np.minimum(earlier[whole], in_run)))
        earlier[missing] = -1
        new = ~missing & ~dup_here & (earlier < 0)
        n = len(pid)
        if (new.all() and whole.all() and n > 1 and np.all(np.diff(h1.view(np.int64)) == 1)
                and line[-1] - line[0] == n - 1):
            ids = h1.view(np.int64)
            self._id_runs.add(int(ids[0]), int(ids[-1]), int(line[0]))
        else:
            self._pids.add(h1[new], h2[new], line[new])
        return earlier

    def earlier_rows(self, frame: pd.DataFrame, dup_here: NDArray[np.bool_],
                     first_line: NDArray[np.int64], times: NDArray[np.float64]
                     ) -> tuple[NDArray[np.bool_], NDArray[np.int64]]:
        """Rows that repeat a row of an earlier chunk: the duplicate mask and first lines.

        ``times``: the rows' times (NaN where none), by which the keys are kept
        (:class:`~mudeca.scenarios.io.timed_hashes.TimedHashes`: a repeated row
        has its first copy's time).  The first chunk has no earlier rows: its
        keys are made only when a second chunk comes (:meth:`_add_first`), so
        that a table of one chunk is never hashed.
        """
        self._row_chunks += 1
        times = np.asarray(times, dtype=np.float64)
        if self._row_chunks == 1:
            snapshot = frame.copy(deep=not _COPY_ON_WRITE)
            self._first = (snapshot, ~dup_here, first_line.copy(), times.copy())
            return dup_here.copy(), first_line.copy()
        self._add_first()
        h1, h2 = _hashes(frame)
        earlier = self._rows.lookup(h1, h2, times)
        new = ~dup_here & (earlier < 0)
        self._rows.add(h1[new], h2[new], first_line[new], times[new])
        # a copy inside this chunk of a row of an earlier chunk points at the earlier one
        seen = earlier >= 0
        if seen.any() and dup_here.any():
            by_first = dict(zip(first_line[seen].tolist(), earlier[seen].tolist(), strict=True))
            earlier = np.array([by_first.get(f, e) if d else e for f, e, d in
                                zip(first_line.tolist(), earlier.tolist(), dup_here.tolist(),
                                    strict=True)], dtype=np.int64)
        seen = earlier >= 0
        return dup_here | seen, np.where(seen, earlier, first_line)

    def _add_first(self) -> None:
        """Remember the first chunk's rows (:meth:`earlier_rows`)."""
        if self._first is not None:
            frame, new, line, times = self._first
            self._first = None
            h1, h2 = _hashes(frame)
            self._rows.add(h1[new], h2[new], line[new], times[new])

    def label_codes(self, labels: NDArray[np.object_]) -> NDArray[np.int64]:
        """Codes of label texts, ``0, 1, 2, ...`` in order of first appearance in the file."""
        codes, uniques = pd.factorize(labels)
        table = self._labels
        mapped = np.empty(len(uniques), dtype=np.int64)
        for k, u in enumerate(uniques.tolist()):
            mapped[k] = table.setdefault(u, len(table))
        return mapped[codes] if len(codes) else np.zeros(0, dtype=np.int64)

    def count(self, n_rows: int, rejected: list[dict[str, Any]]) -> None:
        """Count a chunk's rows and rejected rows."""
        self.rows += n_rows
        self.n_rejected += len(rejected)
        if rejected and self.first_rejected is None:
            self.first_rejected = rejected[0]

    def elevations_on_2d(self, sensor: NDArray[np.int64], is_2d_row: NDArray[np.bool_],
                         has_elevation: NDArray[np.bool_]) -> None:
        """Count the 2-D sensors' plots (valid rows) and those that carry an elevation."""
        S = len(self.sensor_ids)
        self._elev_2d += np.bincount(sensor[is_2d_row], minlength=S)
        self._elev_hits += np.bincount(sensor[is_2d_row & has_elevation], minlength=S)

    def finish(self) -> None:
        """The whole-file checks, after the last chunk.

        Raises
        ------
        InputError
            No data rows, or every row rejected.
        """
        src = self.src
        if self.rows == 0:
            raise InputError(f"{src}: the table has no plots (no data rows)", path=src)
        if self.n_rejected == self.rows:
            first = self.first_rejected or {"row": 0, "reason": ""}
            raise InputError(
                f"{src}: no usable plots: all {self.rows} rows rejected "
                f"(first: line {first['row']}: {first['reason']})",
                path=src,
            )
        if self._elev_hits.any():  # one warning per sensor, as for a whole table
            sensor = np.repeat(np.arange(len(self.sensor_ids)), self._elev_2d)
            has = np.concatenate([np.arange(n) < h for n, h in
                                  zip(self._elev_2d, self._elev_hits, strict=True)])
            elevation_on_2d(src, self.sensor_ids, sensor, np.ones(len(sensor), bool), has)
