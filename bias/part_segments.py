"""Which stored parts of a streaming estimator's data wait for a segment boundary.

:class:`LastSegments` remembers, per stored part, the segment
(:func:`~mudeca.bias.alignment.segment_index`) of its latest plot (and of each
of its plots, :meth:`LastSegments.indices`): the
incremental least-squares solve looks at every part still waiting at every
update, and each part's answer is worked out once.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from mudeca.bias.alignment import segment_index
from mudeca.tracker.plots import PlotArrays

IntArray = NDArray[np.int64]

__all__ = ["LastSegments"]


def _cached(cache: dict, part: PlotArrays, segment: float, origin: float):
    """What ``cache`` holds for ``part`` on the grid ``(segment, origin)``; None if nothing
    (an entry is ``(part, segment, origin, value)`` under ``id(part)``: the part itself is
    kept, so that its id is not reused by another while the entry lives)."""
    got = cache.get(id(part))
    if got is not None and got[0] is part and got[1] == segment and got[2] == origin:
        return got[3]
    return None


class LastSegments:
    """``segment_index`` of the latest plot of stored parts of data, remembered per part.

    A streaming estimator looks at the parts waiting for the next segment
    boundary at every update; each part's answer is worked out once (for a
    given grid).
    """

    def __init__(self) -> None:
        self._seen: dict[int, tuple[PlotArrays, float, float, int]] = {}
        self._index: dict[int, tuple[PlotArrays, float, float, IntArray]] = {}

    def indices(self, part: PlotArrays, segment: float, origin: float) -> IntArray:
        """``segment_index(part.time, segment, origin)``, worked out once per part and grid
        (read-only: a part waiting for its segments to be absorbed is looked at again at
        every update)."""
        got = _cached(self._index, part, segment, origin)
        if got is not None:
            return got
        if len(self._index) > 64:  # forget the parts gone (the waiting ones are recent)
            self._index.clear()
        idx = segment_index(part.time, segment, origin)
        idx.setflags(write=False)
        self._index[id(part)] = (part, segment, origin, idx)
        return idx

    def suffix(self, parts: list[PlotArrays], segment: float, origin: float,
               k_until: int) -> tuple[int, int]:
        """The stored ``parts`` after the last non-empty one whose latest plot lies in a
        segment before ``k_until``: ``(k, k_last)``, the suffix ``parts[k:]`` and the
        latest segment of its plots (-1: none); each part's latest segment is
        ``int(segment_index(part.time.max(), segment, origin))``."""
        seen = self._seen
        if len(seen) > 2 * len(parts) + 64:  # forget the parts gone
            live = {id(p) for p in parts}
            self._seen = seen = {i: v for i, v in seen.items() if i in live}
        k, k_last = len(parts), -1
        while k > 0:
            part = parts[k - 1]
            if part.time.shape[0]:
                kp = _cached(seen, part, segment, origin)
                if kp is None:
                    kp = int(segment_index(part.time.max(), segment, origin))
                    seen[id(part)] = (part, segment, origin, kp)
                if kp < k_until:
                    break
                k_last = max(k_last, kp)
            k -= 1
        return k, k_last
