"""CAT048 monoradar target reports: one record <-> one :class:`Cat048Report`.

Items (edition 1.32): I010 data source (SAC/SIC), I140 time of day (1/128 s),
I020 target report descriptor (its TYP: what detected the plot), I040
measured position (rho 1/256 NM, theta 360/2^16 degrees), I070 Mode 3/A
(four octal digits), I090 flight level (1/4 FL; pressure altitude), I110 3-D
height (25 ft) and I220 aircraft address (24 bits).  Everything else in a
record is ignored when reading and not written.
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

__all__ = ["PLOT_TYPES", "Cat048Report", "decode_cat048", "encode_cat048"]

#: I048/020 TYP -> the plots table's ``plot_type`` text.
PLOT_TYPES: dict[int, str] = {
    0: "none",                  # no detection
    1: "psr",                   # single PSR detection
    2: "ssr",                   # single SSR detection
    3: "ssr+psr",               # SSR + PSR detection
    4: "modes_allcall",         # single Mode S all-call
    5: "modes_rollcall",        # single Mode S roll-call
    6: "modes_allcall+psr",     # Mode S all-call + PSR
    7: "modes_rollcall+psr",    # Mode S roll-call + PSR
}


@dataclass(frozen=True)
class Cat048Report:
    """The fields of a CAT048 record that mudeca uses (``None``: item absent).

    Attributes
    ----------
    sac, sic : int or None
        Data source (I010).
    time_of_day : float or None
        Seconds since midnight UTC (I140).
    rho_nm, theta_deg : float or None
        Slant range (NM) and azimuth (degrees clockwise from north) (I040).
    typ : int or None
        I020 TYP, see :data:`PLOT_TYPES`.
    flight_level : float or None
        I090, in flight levels (100 ft of pressure altitude); ``None`` also
        when the code is marked garbled (G = 1).
    height_ft : float or None
        I110 3-D height, feet.
    address : int or None
        I220 24-bit aircraft address.
    mode3a : str or None
        I070 Mode 3/A code, four octal digits; ``None`` also when garbled.
    """

    sac: int | None = None
    sic: int | None = None
    time_of_day: float | None = None
    rho_nm: float | None = None
    theta_deg: float | None = None
    typ: int | None = None
    flight_level: float | None = None
    height_ft: float | None = None
    address: int | None = None
    mode3a: str | None = None


def decode_cat048(record: Any) -> Cat048Report:
    """The :class:`Cat048Report` of a parsed libasterix CAT048 record."""
    i090 = record.get_item("090")
    fl = None
    if i090 is not None and i090.variation.get_item("G").as_uint() == 0:
        fl = float(i090.variation.get_item("FL").variation.content.as_quantity("FL"))
    i070 = record.get_item("070")
    mode3a = None
    if i070 is not None and i070.variation.get_item("G").as_uint() == 0:
        mode3a = i070.variation.get_item("MODE3A").variation.content.as_string()
    i220 = record.get_item("220")
    return Cat048Report(
        sac=group_uint(record, "010", "SAC"),
        sic=group_uint(record, "010", "SIC"),
        time_of_day=item_quantity(record, "140", "s"),
        rho_nm=group_quantity(record, "040", "RHO", "NM"),
        theta_deg=group_quantity(record, "040", "THETA", "°"),
        typ=group_uint(record, "020", "TYP"),
        flight_level=fl,
        height_ft=group_quantity(record, "110", "3DH", "ft"),
        address=None if i220 is None else int(i220.as_uint()),
        mode3a=mode3a,
    )


def encode_cat048(report: Cat048Report) -> Any:
    """A libasterix CAT048 record of ``report`` (items that are ``None`` left out).

    The time of day is taken modulo one day and the azimuth modulo 360
    degrees; every other value must fit its item.

    Raises
    ------
    EncodeError
        A value its item cannot carry (a range beyond 256 NM, say).
    """
    items: dict[str, Any] = {}
    if report.sac is not None or report.sic is not None:
        items["010"] = (("SAC", uint_arg(report.sac or 0, 8, "SAC")),
                        ("SIC", uint_arg(report.sic or 0, 8, "SIC")))
    if report.time_of_day is not None:
        tod = quantity_arg(report.time_of_day, 1 / 128, 40, True, "s", "I048/140 time of day")[0]
        raw = round(tod * 128) % round(SECONDS_PER_DAY * 128)
        items["140"] = (raw / 128, "s")
    if report.typ is not None:
        items["020"] = ((uint_arg(report.typ, 3, "I048/020 TYP"), 0, 0, 0, 0, None),)
    if report.rho_nm is not None or report.theta_deg is not None:
        if report.rho_nm is None or report.theta_deg is None:
            raise EncodeError("I048/040 needs both rho and theta")
        rho = quantity_arg(report.rho_nm, 1 / 256, 16, False, "NM", "I048/040 rho")
        theta = quantity_arg(report.theta_deg, 360 / 2**16, 40, True, "°", "I048/040 theta")[0]
        raw = round(theta / (360 / 2**16)) % 2**16
        items["040"] = (("RHO", rho), ("THETA", (raw * 360 / 2**16, "°")))
    if report.mode3a is not None:
        items["070"] = (0, 0, 0, 0, ("MODE3A", mode3a_arg(report.mode3a)))
    if report.flight_level is not None:
        items["090"] = (0, 0, ("FL", quantity_arg(report.flight_level, 0.25, 14, True, "FL",
                                                  "I048/090 flight level")))
    if report.height_ft is not None:
        items["110"] = (0, ("3DH", quantity_arg(report.height_ft, 25.0, 14, True, "ft",
                                                "I048/110 3-D height")))
    if report.address is not None:
        items["220"] = uint_arg(report.address, 24, "I048/220 address")
    return spec(48).cv_record.create(items)
