"""Rotating antennas: is a radar rotating, and when did its beam last cross an azimuth.

A rotating radar stamps each plot when its beam crosses the target, so its plots
satisfy ``azimuth = 2 pi (t - t_north) / T  (mod 2 pi)`` with ``T`` the revolution
period and ``t_north`` a time the beam pointed north: the *beam phase*
``psi_i = 2 pi (t_i - t0) / T - azimuth_i`` is the same for every plot.  A radar
that reports a whole scan at one time (or at times unrelated to azimuth) has
phases spread around the circle, and plots that share their time.

:class:`BeamSweep` estimates, per sensor and from the plots alone (nothing in a
file needs to say that a radar rotates), the circular mean of the beam phase and
decides that a sensor rotates when

- its period ``T`` is known (the sensors file's ``period``),
- at least ``min_plots`` plots have been seen,
- the phases are coherent (mean resultant length ``R >= coherence``; a 0.5 deg
  azimuth noise gives ``R = 0.99996``; uniformly spread phases give ``R ~ 1/sqrt(n)``),
- and few plots share their time (within ``SAME_TIME``) with another plot of the
  sensor: a radar that stamps a whole scan at one time has coherent phases too when
  its targets sit in a narrow sector, but its plots share their times; a rotating
  radar's share a time only when they are within ``360 deg x SAME_TIME / T`` of each
  other in azimuth.  "Few" is ``max_shared``, or for a busy radar what its plot rate
  ``lambda`` alone gives plots stamped independently, ``1 - exp(-2 lambda SAME_TIME)``,
  plus ``max_shared`` (at most :data:`SHARED_CEILING`): 1000 aircraft seen every
  4.8 s share a millisecond with another plot a third of the time, a whole-scan
  stamp nearly always.

:meth:`BeamSweep.last_crossing` then gives, for any azimuths, the latest time
not after ``before`` at which the beam pointed there -- when the closed loop
should have seen a plot of a track in that direction.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]

TWO_PI = 2.0 * np.pi

#: Plots of one sensor closer in time than this (s) count as sharing their time
#: (ASTERIX time stamps are 1/128 s apart; a 4 s radar sweeps 0.09 deg per ms).
SAME_TIME = 1e-3

#: The shared fraction above which a sensor never counts as rotating, whatever its rate.
SHARED_CEILING = 0.8


class BeamSweep:
    """Beam-phase estimate and rotation test of every sensor (see the module docstring).

    Parameters
    ----------
    periods : array_like of float, shape (S,)
        Each sensor's revolution period, s (NaN: unknown, never rotating).
    min_plots : int
        Plots of a sensor before it can be declared rotating.
    coherence : float
        Least mean resultant length of the beam phases of a rotating sensor.
    max_shared : float
        Largest fraction of a rotating sensor's plots that share their time
        with another of its plots, beyond what its plot rate alone gives (see
        the module docstring).
    settle : int
        Plots after which a sensor's verdict and beam phase stay as they are
        (the phase is then known to ``1/sqrt(settle)`` of the azimuth noise, and
        observing costs nothing more).
    """

    def __init__(self, periods: ArrayLike, min_plots: int = 10, coherence: float = 0.9,
                 max_shared: float = 0.2, settle: int = 2000) -> None:
        self.periods = np.asarray(periods, dtype=float).reshape(-1)
        self.min_plots = int(min_plots)
        self.coherence = float(coherence)
        self.max_shared = float(max_shared)
        self.settle = int(settle)
        S = self.periods.size
        self._sum = np.zeros(S, dtype=complex)
        self._n = np.zeros(S, dtype=np.int64)
        self._shared = np.zeros(S, dtype=np.int64)
        self._t0 = np.full(S, np.nan)
        self._t_lo = np.full(S, np.inf)
        self._t_hi = np.full(S, -np.inf)
        self._rotating = np.zeros(S, dtype=bool)
        self._phase: list[tuple[float, float] | None] = [None] * S  # beam_phase, as computed

    def observe(self, s: int, t: ArrayLike, azimuth: ArrayLike) -> None:
        """Add plots of sensor ``s``: times ``t`` (s), azimuths (rad)."""
        T = self.periods[s]
        if not T > 0.0 or self._n[s] >= self.settle:
            return
        t = np.asarray(t, dtype=float)
        self._phase[s] = None  # (t0 and the sum change)
        close = np.diff(np.sort(t)) <= SAME_TIME  # plots with a neighbour that close
        shared = (int(np.count_nonzero(close[1:] | close[:-1]) + int(close[0]) + int(close[-1]))
                  if close.size else 0)
        if np.isnan(self._t0[s]):
            self._t0[s] = float(t[0])
        psi = TWO_PI * (t - self._t0[s]) / T - np.asarray(azimuth, dtype=float)
        self._sum[s] += np.exp(1j * psi).sum()
        self._n[s] += t.size
        self._shared[s] += int(shared)
        n = self._n[s]
        if t.size:
            self._t_lo[s] = min(self._t_lo[s], float(t.min()))
            self._t_hi[s] = max(self._t_hi[s], float(t.max()))
        self._rotating[s] = bool(
            n >= self.min_plots
            and abs(self._sum[s]) >= self.coherence * n
            and self._shared[s] <= self.shared_limit(s) * n
        )

    def shared_limit(self, s: int) -> float:
        """The largest shared fraction of a rotating sensor ``s`` at its plot rate so far."""
        span = self._t_hi[s] - self._t_lo[s]
        if not (span > 0.0 and self._shared[s] > self.max_shared * self._n[s]):
            return self.max_shared  # (the common case: no rate needed)
        rate = (self._n[s] - 1) / span
        return min(SHARED_CEILING, self.max_shared - np.expm1(-2.0 * rate * SAME_TIME))

    def rotating(self, s: int) -> bool:
        """Whether sensor ``s`` is (so far) a rotating radar."""
        return bool(self._rotating[s])

    def undecided(self, s: int) -> bool:
        """Whether sensor ``s`` has a period but too few plots (``min_plots``) to tell
        whether it rotates."""
        return bool(self.periods[s] > 0.0 and self._n[s] < self.min_plots)

    def phase_coherence(self, s: int) -> float:
        """Mean resultant length ``R`` of sensor ``s``'s beam phases (NaN before any plot)."""
        return float(abs(self._sum[s]) / self._n[s]) if self._n[s] else float("nan")

    def beam_phase(self, s: int) -> tuple[float, float]:
        """Sensor ``s``'s ``(t0, psi)``: its first plot's time (s) and mean beam phase (rad)."""
        got = self._phase[s]  # (the loop asks at every sector; a settled phase stays)
        if got is None:
            got = self._phase[s] = (float(self._t0[s]), float(np.angle(self._sum[s])))
        return got

    def last_crossing(self, s: int, azimuth: ArrayLike, before: float) -> Array:
        """Latest time ``<= before`` at which sensor ``s``'s beam pointed at each azimuth.

        Parameters
        ----------
        s : int
            A rotating sensor (:meth:`rotating`).
        azimuth : array_like
            Directions, radians clockwise from north.
        before : float
            Time, s.

        Returns
        -------
        ndarray
            Crossing times, s: ``t0 + T (azimuth + psi) / 2 pi + n T`` with the
            largest ``n`` that keeps them at or before ``before`` (``psi`` the
            mean beam phase).
        """
        T = self.periods[s]
        t0, psi = self.beam_phase(s)
        frac = (np.asarray(azimuth, dtype=float) + psi) / TWO_PI
        n = np.floor((before - t0) / T - frac)
        return t0 + T * (frac + n)
