"""The per-plot results a long ``fuse`` keeps, on disk instead of in memory.

``fuse`` writes every input plot with its compensated value and track, then the
fused plots, so it keeps each valid plot's time, sensor, compensated value,
altitude and label from the loop until the end (the labels are final only
then: a track's plots count once it is confirmed).  In memory that is about
40 bytes a plot, 400 MB for 10^7 plots and growing with the recording.  Past
:data:`SPILL_PLOTS` plots :class:`PlotSpill` writes them to temporary files
instead, in file order, as soon as every plot before them has been through
the loop (the loop takes the plots in time order, the file may be a little out
of it: the plots not yet through wait in a window the length of a batch).
:class:`SpilledPlots` reads them back a slice at a time, for the plot rows
(:func:`~mudeca.scenarios.io.fused_writer.write_fused`) and the fusion
(:mod:`mudeca.scenarios.io.spilled_fusion`); its files are removed when it is
closed or dropped.  The written table is the same, to the byte, as from the
plots kept in memory.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import weakref
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mudeca.tracker.plots import PlotArrays

__all__ = ["SPILL_PLOTS", "PlotSpill", "SpilledPlots"]

#: Valid plots (as estimated before reading) from which ``fuse`` keeps them on disk.
SPILL_PLOTS = 2_000_000
#: Plots per slice read back.
SLICE_PLOTS = 1 << 20

# name: (dtype, values per plot); "valid" is per data row, the others per valid plot
_COLUMNS: dict[str, tuple[Any, int]] = {
    "time": (np.float64, 1), "sensor": (np.int16, 1), "z": (np.float64, 3),
    "altitude": (np.float64, 1), "label": (np.int32, 1), "valid": (np.bool_, 1),
}


class SpilledPlots:
    """The kept plots on disk (:class:`PlotSpill`), read back a slice at a time.

    Attributes
    ----------
    n : int
        Valid plots.
    rows : int
        Data rows (``valid`` has one value per row).
    used : int
        Plots on confirmed tracks.
    track_ids : ndarray of int64
        The confirmed tracks, sorted.
    track_last : ndarray of int64
        The position of each confirmed track's last plot.
    first_track : int or None
        The track of the first plot (in file order) on a confirmed track.
    """

    def __init__(self, folder: str, n: int, rows: int) -> None:
        self.folder = folder
        self.n, self.rows = n, rows
        self.used = 0
        self.track_ids = np.zeros(0, np.int64)
        self.track_last = np.zeros(0, np.int64)
        self.first_track: int | None = None
        self._cleanup = weakref.finalize(self, shutil.rmtree, folder, True)

    def path(self, name: str) -> str:
        """The file of a column (see ``_COLUMNS``)."""
        return os.path.join(self.folder, name)

    def read(self, name: str, a: int, b: int) -> NDArray[Any]:
        """Values ``a:b`` of a column (plots, or rows for ``valid``)."""
        dtype, width = _COLUMNS[name]
        item = np.dtype(dtype).itemsize * width
        out = np.fromfile(self.path(name), dtype=dtype, count=(b - a) * width, offset=a * item)
        return out.reshape(-1, 3) if width == 3 else out

    def plots(self, a: int, b: int) -> tuple[PlotArrays, NDArray[np.int32]]:
        """Plots ``a:b`` (compensated, ``row`` zeros) and their confirmed labels."""
        n = b - a
        return (PlotArrays(self.read("time", a, b), self.read("sensor", a, b),
                           self.read("z", a, b), self.read("altitude", a, b),
                           np.zeros(n, dtype=np.int64)), self.read("label", a, b))

    def confirm(self, confirmed: Any) -> None:
        """Map the labels through the loop's ``confirmed`` (-1: never confirmed), in place,
        and count the confirmed tracks' plots and last positions."""
        ids: dict[int, int] = {}
        with open(self.path("label"), "r+b") as f:
            for a in range(0, self.n, SLICE_PLOTS):
                lab = self.read("label", a, min(self.n, a + SLICE_PLOTS))
                lab = np.asarray(confirmed(lab), dtype=np.int32)
                f.seek(a * 4)
                f.write(lab.tobytes())
                good = np.flatnonzero(lab >= 0)
                self.used += int(good.size)
                if good.size and self.first_track is None:
                    self.first_track = int(lab[good[0]])
                u, last = np.unique(lab[good][::-1], return_index=True)
                for t, k in zip(u.tolist(), (a + good[::-1][last]).tolist(), strict=True):
                    ids[t] = max(ids.get(t, -1), k)
        self.track_ids = np.array(sorted(ids), dtype=np.int64)
        self.track_last = np.array([ids[t] for t in self.track_ids.tolist()], dtype=np.int64)

    def close(self) -> None:
        """Remove the files."""
        self._cleanup()


class PlotSpill:
    """Writes the kept plots to disk in file order as the loop finishes them.

    :meth:`add` takes each chunk's valid plots as read (their time, sensor and
    altitude, and every row's validity), :meth:`put` the loop's compensated
    values and labels of a batch (by position); the plots up to the first one
    the loop has not had yet are written out.
    """

    def __init__(self) -> None:
        self.folder = tempfile.mkdtemp(prefix="mudeca-fuse-")
        self._files = {k: open(os.path.join(self.folder, k), "wb")  # noqa: SIM115
                       for k in _COLUMNS}
        self._base = 0  # plots before this are on disk
        self._win: dict[str, NDArray[Any]] = {
            "time": np.zeros(0), "sensor": np.zeros(0, np.int16), "z": np.zeros((0, 3)),
            "altitude": np.zeros(0), "label": np.zeros(0, np.int32), "done": np.zeros(0, bool)}
        self.n = self.rows = 0

    def add(self, a: PlotArrays, valid: NDArray[np.bool_]) -> None:
        """A chunk's valid plots (file order) and its rows' validity."""
        self._files["valid"].write(np.ascontiguousarray(valid, dtype=np.bool_).tobytes())
        self.rows += len(valid)
        k = len(a)
        self.n += k
        new = {"time": a.time, "sensor": a.sensor.astype(np.int16), "z": np.zeros((k, 3)),
               "altitude": np.asarray(a.altitude, dtype=np.float64),
               "label": np.zeros(k, np.int32), "done": np.zeros(k, bool)}
        self._win = {c: np.concatenate((v, new[c])) for c, v in self._win.items()}

    def put(self, seq: NDArray[np.int64], z: NDArray[np.float64], label: NDArray[np.int64]
            ) -> None:
        """The loop's results for the plots at positions ``seq``."""
        i = seq - self._base
        self._win["z"][i] = z
        self._win["label"][i] = label
        self._win["done"][i] = True
        done = self._win["done"]
        k = len(done) if done.all() else int(np.argmin(done))
        if k:
            self._write(k)

    def _write(self, k: int) -> None:
        for c in ("time", "sensor", "z", "altitude", "label"):
            self._files[c].write(np.ascontiguousarray(self._win[c][:k]).tobytes())
        self._win = {c: v[k:].copy() for c, v in self._win.items()}
        self._base += k

    def finish(self) -> SpilledPlots:
        """Close the files (every plot through the loop)."""
        if not self._win["done"].all():
            raise RuntimeError("plots not through the loop")
        self._write(len(self._win["done"]))
        for f in self._files.values():
            f.close()
        return SpilledPlots(self.folder, self.n, self.rows)

    def discard(self) -> None:
        """Close and remove the files (the run failed or is read again)."""
        for f in self._files.values():
            f.close()
        shutil.rmtree(self.folder, ignore_errors=True)
