"""Data sources: which sensor of a sensors file a SAC/SIC pair belongs to.

A sensor names its ASTERIX data source with the sensors file's optional keys
``sac = N`` and ``sic = N`` (0-255, read into ``Sensor.extra``).
:func:`source_map` maps the pairs to sensor indices for reading;
:func:`assign_sources` gives every sensor a pair for writing (the file's, or
``sac = 0, sic = index + 1`` -- the next free SIC when that one is taken).
"""

from __future__ import annotations

from dataclasses import replace

from mudeca.tracker.sensors import Sensor, SensorSet

__all__ = ["assign_sources", "sensor_source", "source_map", "source_text"]


def sensor_source(sensor: Sensor) -> tuple[int, int] | None:
    """The ``(sac, sic)`` a sensor's file entry gives, or ``None``."""
    sac, sic = sensor.extra.get("sac"), sensor.extra.get("sic")
    if sac is None or sic is None:
        return None
    return int(sac), int(sic)  # type: ignore[call-overload]


def source_text(sac: int, sic: int) -> str:
    """``SAC/SIC`` as written in messages, e.g. ``0/7``."""
    return f"{sac}/{sic}"


def source_map(sensors: SensorSet) -> dict[tuple[int, int], int]:
    """``{(sac, sic): sensor index}`` of the sensors that name their data source."""
    return {src: k for k, s in enumerate(sensors) if (src := sensor_source(s)) is not None}


def assign_sources(sensors: SensorSet) -> SensorSet:
    """Every sensor with a data source: its own, or ``sac = 0``, ``sic = index + 1``.

    A default pair already taken by another sensor moves to the next free SIC
    of SAC 0.  The sensors keep everything else; ``extra`` gains ``sac`` and
    ``sic``.
    """
    taken = set(source_map(sensors).keys())
    out = []
    for k, s in enumerate(sensors):
        if sensor_source(s) is None:
            sic = k + 1
            while (0, sic) in taken:
                sic += 1
            if sic > 255:
                raise ValueError("no free SIC of SAC 0 left for a default data source")
            taken.add((0, sic))
            s = replace(s, extra={**s.extra, "sac": 0, "sic": sic})
        out.append(s)
    return SensorSet(tuple(out), origin=sensors.origin)
