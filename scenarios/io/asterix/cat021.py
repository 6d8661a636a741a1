"""CAT021 ADS-B target reports: one record <-> one :class:`Cat021Report`.

Items (edition 2.7; the 2.x UAP): I010 data source (the ground station's
SAC/SIC), I040 target report descriptor (written with every flag 0: a
24-bit ICAO address, no differential correction), I071 time of applicability
for position (1/128 s; a report without it falls back on I073, the time of
message reception for position), I130 position (180/2^23 degrees) or I131
high-resolution position (180/2^30 degrees, preferred and written), I140
geometric height (6.25 ft), I080 target address (24 bits), I090 quality
indicators (its NACp, 0-11, sits in the first extension) and I070 Mode 3/A.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from mudeca.scenarios.io.asterix.fields import (
    EncodeError,
    group_quantity,
    group_uint,
    item_quantity,
    mode3a_arg,
    quantity_arg,
    uint_arg,
)
from mudeca.scenarios.io.asterix.specs import SECONDS_PER_DAY, spec

__all__ = ["Cat021Report", "decode_cat021", "encode_cat021"]

_LSB_HR = 180.0 / 2**30


@dataclass(frozen=True)
class Cat021Report:
    """The fields of a CAT021 record that mudeca uses (``None``: item absent).

    Attributes
    ----------
    sac, sic : int or None
        Data source: the ADS-B ground station (I010).
    time_of_day : float or None
        Time of applicability for position (I071), else time of message
        reception for position (I073), seconds since midnight UTC.
    lat, lon : float or None
        WGS-84 degrees (I131, else I130).
    geometric_height_ft : float or None
        I140, feet above the WGS-84 ellipsoid.
    address : int or None
        I080 24-bit target address.
    nacp : int or None
        I090 NACp (navigation accuracy category for position, 0-11).
    mode3a : str or None
        I070, four octal digits.
    """

    sac: int | None = None
    sic: int | None = None
    time_of_day: float | None = None
    lat: float | None = None
    lon: float | None = None
    geometric_height_ft: float | None = None
    address: int | None = None
    nacp: int | None = None
    mode3a: str | None = None


def decode_cat021(record: Any) -> Cat021Report:
    """The :class:`Cat021Report` of a parsed libasterix CAT021 record."""
    tod = item_quantity(record, "071", "s")
    if tod is None:
        tod = item_quantity(record, "073", "s")
    pos = "131" if record.get_item("131") is not None else "130"
    i080 = record.get_item("080")
    i070 = record.get_item("070")
    return Cat021Report(
        sac=group_uint(record, "010", "SAC"),
        sic=group_uint(record, "010", "SIC"),
        time_of_day=tod,
        lat=group_quantity(record, pos, "LAT", "°"),
        lon=group_quantity(record, pos, "LON", "°"),
        geometric_height_ft=item_quantity(record, "140", "ft"),
        address=None if i080 is None else int(i080.as_uint()),
        nacp=group_uint(record, "090", "NACP"),
        mode3a=None if i070 is None
        else i070.variation.get_item("MODE3A").variation.content.as_string(),
    )


def encode_cat021(report: Cat021Report) -> Any:
    """A libasterix CAT021 record of ``report`` (``None`` items left out; I040 always).

    The position goes to I131 (high resolution), the time to I071.

    Raises
    ------
    EncodeError
        A value its item cannot carry.
    """
    items: dict[str, Any] = {"040": ((0, 0, 0, 0, None),)}
    if report.sac is not None or report.sic is not None:
        items["010"] = (("SAC", uint_arg(report.sac or 0, 8, "SAC")),
                        ("SIC", uint_arg(report.sic or 0, 8, "SIC")))
    if report.time_of_day is not None:
        tod = quantity_arg(report.time_of_day, 1 / 128, 40, True, "s", "I021/071 time")[0]
        raw = round(tod * 128) % round(SECONDS_PER_DAY * 128)
        items["071"] = (raw / 128, "s")
    if report.lat is not None or report.lon is not None:
        if report.lat is None or report.lon is None:
            raise EncodeError("I021/131 needs both latitude and longitude")
        items["131"] = (("LAT", quantity_arg(report.lat, _LSB_HR, 32, True, "°", "latitude")),
                        ("LON", quantity_arg(report.lon, _LSB_HR, 32, True, "°", "longitude")))
    if report.address is not None:
        items["080"] = uint_arg(report.address, 24, "I021/080 address")
    if report.geometric_height_ft is not None:
        items["140"] = quantity_arg(report.geometric_height_ft, 6.25, 16, True, "ft",
                                    "I021/140 geometric height")
    if report.nacp is not None:
        items["090"] = ((0, 0, None), (0, 0, uint_arg(report.nacp, 4, "I021/090 NACp"), None))
    if report.mode3a is not None:
        items["070"] = (0, ("MODE3A", mode3a_arg(report.mode3a)))
    return spec(21).cv_record.create(items)
