"""Track-to-ADS-B association at scale: many aircraft, an hour of reports, pieces of tracks.

``M`` aircraft on straight random courses at 150-250 m/s over a 400 km square, ADS-B
every second (``M x 3600`` reports), a radar plot of each every 5 s with 100 m noise
and the whole picture 500 m off (a reference radar's absolute bias), each aircraft
one track cut into 120 s pieces (:func:`mudeca.association.adsb_tracks.segment_labels`).
Prints the time of :func:`mudeca.association.adsb_tracks.track_addresses` and the
share of plots given their own aircraft.

    python benchmarks/bench_adsb_association.py [--aircraft 300] [--hours 1]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from mudeca.association.adsb_tracks import segment_labels, track_addresses
from mudeca.tracker.adsb import AdsbPoints


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--aircraft", type=int, default=300)
    ap.add_argument("--hours", type=float, default=1.0)
    a = ap.parse_args()
    rng = np.random.default_rng(0)
    M, T = a.aircraft, 3600.0 * a.hours
    p0 = rng.uniform(-200e3, 200e3, (M, 2))
    hd = rng.uniform(0, 2 * np.pi, M)
    v = rng.uniform(150, 250, M)
    vel = np.column_stack((v * np.cos(hd), v * np.sin(hd)))
    ta = np.arange(0.0, T, 1.0)
    n = M * ta.size
    q = np.zeros((n, 3))
    q[:, :2] = (p0[:, None, :] + vel[:, None, :] * ta[None, :, None]).reshape(-1, 2)
    q[:, 2] = 9000.0
    address = np.repeat(np.arange(M) + 0x400000, ta.size)
    pts = AdsbPoints(np.arange(n), np.zeros(n, np.int64), np.tile(ta, M), q,
                     np.broadcast_to(np.eye(3) * 100.0, (n, 3, 3)), np.full(n, 10.0),
                     np.full(n, 5.0), np.ones(n, bool), address)
    tr = np.arange(0.3, T, 5.0)
    xy = (p0[:, None, :] + vel[:, None, :] * tr[None, :, None]).reshape(-1, 2)
    xy += rng.normal(0.0, 100.0, xy.shape) + [400.0, -300.0]
    qr = np.column_stack((xy, np.full(len(xy), 9000.0)))
    track, t = np.repeat(np.arange(M), tr.size), np.tile(tr, M)
    units = segment_labels(t, track, 120.0)
    t0 = time.perf_counter()
    res = track_addresses(t, qr, units, pts)
    dt = time.perf_counter() - t0
    right = float(np.mean(res.of(units) == track + 0x400000))
    print(f"{M} aircraft, {n} ADS-B reports, {len(t)} radar plots in {units.max() + 1} pieces: "
          f"{dt:.2f} s ({len(t) / dt:.3g} plots/s), plots given their aircraft {100 * right:.2f} %"
          f", {res.n_ambiguous} pieces ambiguous")


if __name__ == "__main__":
    main()
