"""ADS-B entries of the sensors file: ``[[sensor]]`` tables with ``kind = "adsb"``.

CONTRACT.md section 6 "ADS-B as a reference"::

    [[sensor]]
    id = "ADSB"
    kind = "adsb"                              # default kind: "radar"
    sigma = { horizontal = 30.0, vertical = 15.0 }   # 1-sigma, metres
    reference = true                           # optional: absolute registration
    period = 1.0                               # optional: update interval, s
    sac = 0                                    # optional CAT021 data source
    sic = 200

An ADS-B source has no position, site, orientation, measures or polar sigma:
a radar key on an ADS-B entry is a one-line error naming it.  Its reports are
WGS-84 positions, so a sensors file with an ADS-B source needs a geodetic
common frame (``[frame] origin`` or geodetic radar sites).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

from mudeca.scenarios.io.checks import check_keys, describe, toml_number, toml_table
from mudeca.scenarios.io.errors import InputError
from mudeca.tracker.sensors import ADSB, RADAR, SENSOR_KINDS, Sensor, make_adsb_sensor

__all__ = ["ADSB_KEYS", "ADSB_SIGMA_KEYS", "RADAR_ONLY_KEYS", "adsb_sensor_dict",
           "parse_adsb_table", "sensor_kind"]

#: Keys allowed in an ADS-B ``[[sensor]]`` table.
ADSB_KEYS: tuple[str, ...] = ("id", "kind", "sigma", "reference", "period", "sac", "sic")
#: Keys of an ADS-B source's ``sigma`` table (metres, 1-sigma, both required).
ADSB_SIGMA_KEYS: tuple[str, str] = ("horizontal", "vertical")
#: Sensors-file keys that only a radar has.
RADAR_ONLY_KEYS: tuple[str, ...] = ("position", "site", "orientation", "measures")
#: Largest ADS-B sigma accepted (m): a bigger one is a unit mistake.
ADSB_SIGMA_LIMIT = 1e5


def sensor_kind(tbl: Mapping[str, Any], where: str) -> str:
    """The table's ``kind``: ``"radar"`` (the default) or ``"adsb"``.

    Raises
    ------
    InputError
        ``kind`` is not one of :data:`~mudeca.tracker.sensors.SENSOR_KINDS`.
    """
    kind = tbl.get("kind", RADAR)
    if kind not in SENSOR_KINDS:
        raise InputError(f"{where}: kind must be \"radar\" or \"adsb\" (got {describe(kind)})",
                         key="kind")
    return str(kind)


def parse_adsb_table(tbl: Mapping[str, Any], where: str,
                     extra_keys: Iterable[str] = ()) -> Sensor:
    """Validate an ADS-B ``[[sensor]]`` table (id already checked) and build its sensor.

    Parameters
    ----------
    tbl : mapping
        The parsed table, with ``kind = "adsb"``.
    where : str
        Message prefix naming file, table and id.
    extra_keys : iterable of str
        Keys the caller allows beyond :data:`ADSB_KEYS` (checked by the caller).

    Returns
    -------
    Sensor
        From :func:`~mudeca.tracker.sensors.make_adsb_sensor` (``extra`` not yet set).

    Raises
    ------
    InputError
        A radar key (:data:`RADAR_ONLY_KEYS`), an unknown key, ``sigma`` not
        ``{horizontal, vertical}`` with both > 0 and <= 1e5 m, ``reference``
        not a boolean, ``period`` not > 0.
    """
    for key in tbl:
        if key in RADAR_ONLY_KEYS:
            raise InputError(f"{where}: key {key!r} is for radars: an ADS-B source "
                             f"(kind = \"adsb\") has no {key}", key=key)
    check_keys(tbl, ADSB_KEYS + tuple(extra_keys), where)
    if "sigma" not in tbl:
        raise InputError(f"{where}: missing key 'sigma' (sigma = {{ horizontal = m, vertical = "
                         "m }, 1-sigma)", key="sigma")
    sig = toml_table(tbl["sigma"], where, "sigma")
    check_keys(sig, ADSB_SIGMA_KEYS, where, prefix="sigma.")
    hv = []
    for k in ADSB_SIGMA_KEYS:
        if k not in sig:
            raise InputError(f"{where}: sigma needs '{k}' (metres)", key=f"sigma.{k}")
        hv.append(toml_number(sig[k], where, f"sigma.{k}", positive=True,
                              hi=ADSB_SIGMA_LIMIT))
    ref = tbl.get("reference", False)
    if not isinstance(ref, bool):
        raise InputError(f"{where}: reference must be true or false (got {describe(ref)})",
                         key="reference")
    period = tbl.get("period")
    if period is not None:
        period = toml_number(period, where, "period", positive=True, hi=1e5)
    return make_adsb_sensor(str(tbl["id"]), horizontal=hv[0], vertical=hv[1], reference=ref,
                            period=period)


def adsb_sensor_dict(s: Sensor) -> dict[str, Any]:
    """The sensors-file table of an ADS-B sensor (without ``sac``/``sic``)."""
    if s.kind != ADSB or s.adsb_sigma is None:
        raise ValueError(f"sensor {s.id!r} is not an ADS-B source")
    d: dict[str, Any] = {"id": s.id, "kind": ADSB,
                         "sigma": {"horizontal": float(s.adsb_sigma[0]),
                                   "vertical": float(s.adsb_sigma[1])},
                         "reference": bool(s.reference)}
    if s.period is not None:
        d["period"] = float(s.period)
    return d
