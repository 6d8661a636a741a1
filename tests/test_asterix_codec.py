"""ASTERIX codec: each category's items through libasterix and back, and malformed blocks.

Truth used here: the ASTERIX specifications' bit layouts (CAT048 1.32,
CAT034 1.29, CAT021 2.x), written out byte by byte in the tests below (not
produced by the library), and the items' resolutions (1/128 s, 1/256 NM,
360/2^16 degrees, 1/4 FL, 25 ft, 180/2^30 degrees, 6.25 ft).
"""

from __future__ import annotations

import pytest

from mudeca.scenarios.io.asterix.blocks import BlockError, iter_blocks, parse_records
from mudeca.scenarios.io.asterix.cat021 import Cat021Report, decode_cat021, encode_cat021
from mudeca.scenarios.io.asterix.cat034 import Cat034Message, decode_cat034, encode_cat034
from mudeca.scenarios.io.asterix.cat048 import Cat048Report, decode_cat048, encode_cat048
from mudeca.scenarios.io.asterix.fields import EncodeError
from mudeca.scenarios.io.asterix.reader import read_recording
from mudeca.scenarios.io.asterix.specs import RESOLUTION, spec
from mudeca.scenarios.io.errors import InputError

#: A CAT048 record written from the specification: FSPEC FD 80 (I010, I140, I020,
#: I040, I070, I090; I220), SAC 5 / SIC 17, 12:34:56.5 (5797952/128 s), TYP 5
#: (Mode S roll-call), rho 100.5 NM (25728/256), theta 90 deg (16384 * 360/2^16),
#: Mode 3/A 1234 (octal 001 010 011 100), FL 350 (1400 quarters), address 4CA2B1.
HAND_CAT048 = bytes.fromhex("300016" "fd80" "0511" "587840" "a0" "64804000" "029c" "0578"
                            "4ca2b1")
#: With I110 (FRN 19: FSPEC FD 81 08): a 3-D height of 10 000 ft (400 x 25 ft).
HAND_CAT048_3D = bytes.fromhex("300019" "fd8108" "0511" "587840" "a0" "64804000" "029c"
                               "0578" "4ca2b1" "0190")
#: A CAT034 north marker: FSPEC E8 (I010, I000, I030, I041), type 1, 12:34:56.5,
#: antenna period 4 s (512/128).
HAND_CAT034 = bytes.fromhex("30000c".replace("30", "22", 1) + "e8" "0511" "01" "587840"
                            "0200")


def _records(raw: bytes):
    out = []
    for block in iter_blocks(raw):
        assert not isinstance(block, BlockError), block
        out += [(block.category, rec) for _, rec in parse_records(block)]
    return out


def test_hand_built_cat048_record_decodes_to_the_specified_values() -> None:
    [(cat, rec)] = _records(HAND_CAT048)
    assert cat == 48
    r = decode_cat048(rec)
    assert (r.sac, r.sic) == (5, 17)
    assert r.time_of_day == 45296.5
    assert r.rho_nm == 100.5 and r.theta_deg == 90.0
    assert r.typ == 5 and r.mode3a == "1234" and r.flight_level == 350.0
    assert r.address == 0x4CA2B1 and r.height_ft is None
    [(_, rec3)] = _records(HAND_CAT048_3D)
    assert decode_cat048(rec3).height_ft == 10000.0
    # and the library writes the same bytes back
    assert spec(48).create([encode_cat048(r)]).unparse().to_bytes() == HAND_CAT048


def test_hand_built_cat034_north_marker() -> None:
    [(cat, rec)] = _records(HAND_CAT034)
    m = decode_cat034(rec)
    assert cat == 34
    assert m == Cat034Message(sac=5, sic=17, message_type=1, time_of_day=45296.5,
                              rotation_period=4.0)
    assert spec(34).create([encode_cat034(m)]).unparse().to_bytes() == HAND_CAT034


@pytest.mark.parametrize("field, values, lsb", [
    ("time_of_day", [0.0, 0.004, 12345.678, 86399.99], RESOLUTION["time"]),
    ("rho_nm", [0.0, 1e-3, 100.1234, 255.99], 1 / 256),
    ("theta_deg", [0.0, 0.001, 123.4567, 359.997], RESOLUTION["azimuth"]),
    ("flight_level", [-10.0, 0.1, 350.37, 2000.0], 0.25),
    ("height_ft", [-1000.0, 12.0, 35012.0, 100000.0], 25.0),
])
def test_cat048_items_round_trip_within_half_a_resolution(field, values, lsb) -> None:
    base = dict(sac=1, sic=2, time_of_day=10.0, rho_nm=10.0, theta_deg=10.0)
    for v in values:
        r = Cat048Report(**{**base, field: v})
        raw = spec(48).create([encode_cat048(r)]).unparse().to_bytes()
        got = getattr(decode_cat048(_records(raw)[0][1]), field)
        err = got - v
        if field == "theta_deg":
            err = (err + 180.0) % 360.0 - 180.0
        if field == "time_of_day":
            err = (err + 43200.0) % 86400.0 - 43200.0
        assert abs(err) <= lsb / 2 + 1e-9, (field, v, got)


def test_cat048_text_items_and_plot_types_round_trip() -> None:
    for typ in range(8):
        for addr, code in ((0x000001, "0000"), (0xFFFFFF, "7777"), (0x4CA2B1, "0715")):
            r = Cat048Report(sac=255, sic=0, time_of_day=1.0, rho_nm=1.0, theta_deg=45.0,
                             typ=typ, address=addr, mode3a=code)
            raw = spec(48).create([encode_cat048(r)]).unparse().to_bytes()
            assert decode_cat048(_records(raw)[0][1]) == r


def test_cat048_garbled_codes_are_left_out() -> None:
    raw = bytearray(HAND_CAT048)
    raw[15] |= 0x40  # I070: G bit
    raw[17] |= 0x40  # I090: G bit
    r = decode_cat048(_records(bytes(raw))[0][1])
    assert r.mode3a is None and r.flight_level is None and r.rho_nm == 100.5


def test_cat021_round_trip_per_item() -> None:
    r = Cat021Report(sac=10, sic=20, time_of_day=43200.25, lat=51.4775, lon=-0.461389,
                     geometric_height_ft=35012.5, address=0x406B90, nacp=9, mode3a="7000")
    raw = spec(21).create([encode_cat021(r)]).unparse().to_bytes()
    got = decode_cat021(_records(raw)[0][1])
    assert (got.sac, got.sic, got.address, got.nacp, got.mode3a) == (10, 20, 0x406B90, 9,
                                                                      "7000")
    assert abs(got.time_of_day - r.time_of_day) <= RESOLUTION["time"] / 2
    assert abs(got.lat - r.lat) <= RESOLUTION["latlon_hr_deg"] / 2 + 1e-15
    assert abs(got.lon - r.lon) <= RESOLUTION["latlon_hr_deg"] / 2 + 1e-15
    assert abs(got.geometric_height_ft - r.geometric_height_ft) <= 6.25 / 2
    # no NACp, no Mode 3/A, no address: absent, not zero
    bare = Cat021Report(sac=1, sic=2, time_of_day=5.0, lat=-33.0, lon=151.0)
    raw = spec(21).create([encode_cat021(bare)]).unparse().to_bytes()
    got = decode_cat021(_records(raw)[0][1])
    assert got.nacp is None and got.address is None and got.mode3a is None
    assert got.geometric_height_ft is None


def test_cat021_low_resolution_position_and_reception_time_are_read() -> None:
    rec = spec(21).cv_record.create({
        "010": (("SAC", 1), ("SIC", 2)), "040": ((0, 0, 0, 0, None),),
        "073": (100.5, "s"), "130": (("LAT", (45.0, "°")), ("LON", (-120.0, "°"))),
    })
    got = decode_cat021(rec)
    assert got.time_of_day == 100.5 and got.lat == 45.0
    assert abs(got.lon + 120.0) <= RESOLUTION["latlon_deg"] / 2


@pytest.mark.parametrize("report, what", [
    (Cat048Report(rho_nm=256.5, theta_deg=0.0), "rho"),
    (Cat048Report(rho_nm=-1.0, theta_deg=0.0), "rho"),
    (Cat048Report(rho_nm=float("nan"), theta_deg=0.0), "finite"),
    (Cat048Report(flight_level=5000.0), "flight level"),
    (Cat048Report(height_ft=300000.0), "height"),
    (Cat048Report(mode3a="1238"), "octal"),
    (Cat048Report(address=2**24), "address"),
    (Cat048Report(sac=256, sic=0), "SAC"),
])
def test_values_an_item_cannot_carry_are_errors_not_wrapped(report, what) -> None:
    # libasterix itself would wrap them silently (300 NM -> 44 NM)
    with pytest.raises(EncodeError, match=what):
        encode_cat048(report)
    with pytest.raises(EncodeError, match="period"):
        encode_cat034(Cat034Message(rotation_period=600.0))


GOOD = HAND_CAT048 + HAND_CAT034


@pytest.mark.parametrize("raw, offset, words", [
    (GOOD + b"\x30\x00", len(GOOD), "truncated data block header"),
    (GOOD + b"\x30\x00\x02", len(GOOD), "below 3"),
    (GOOD + b"\x30\x00\x40\xfd", len(GOOD), "runs past the end of the file"),
    # FSPEC with FX set on its last byte: it runs past the record (the block)
    (HAND_CAT034 + bytes.fromhex("300005ffff"), len(HAND_CAT034) + 3, "FSPEC runs past"),
    # I040 announced but only 2 of its 4 bytes there: an item shorter than its definition
    (HAND_CAT034 + bytes.fromhex("300006" "10" "6480"), len(HAND_CAT034) + 3,
     "an item runs past"),
    # the second record of a block is cut short
    (bytes.fromhex("30001b") + HAND_CAT048[3:] + bytes.fromhex("fd80051158"), 22,
     "record 2 of the data block at byte 0"),
])
def test_malformed_blocks_name_their_byte_offset(raw, offset, words) -> None:
    with pytest.raises(InputError) as err:
        read_recording(raw, "rec.ast")
    msg = str(err.value)
    assert msg.startswith(f"rec.ast: byte {offset}: ") and words in msg, msg
    assert "\n" not in msg
    rec = read_recording(raw, "rec.ast", skip_invalid=True)
    assert [b["offset"] for b in rec.invalid] == [offset]
    assert words in rec.invalid[0]["reason"]


def test_skip_invalid_goes_on_after_a_bad_record_and_counts_each_block() -> None:
    bad = HAND_CAT034 + bytes.fromhex("300006" "10" "6480")  # record cut short
    raw = GOOD + bad + GOOD + bad
    rec = read_recording(raw, "rec.ast", skip_invalid=True)
    assert len(rec.invalid) == 2
    assert len(rec.tables[48]) == 2 and len(rec.tables[34]) == 4
    # records are numbered in file order over the valid blocks
    assert rec.tables[48]["record"].tolist() == [0, 3]


def test_thousands_of_blocks_do_not_overflow_the_stack() -> None:
    # libasterix's RawDatablock.parse recurses once per block
    raw = bytes.fromhex("3e0003") * 5000 + HAND_CAT048
    rec = read_recording(raw, "many.ast")
    assert rec.other_categories == {62: 5000} and len(rec.tables[48]) == 1


def test_the_progress_bar_can_be_asked_for() -> None:
    rec = read_recording(GOOD * 10, "rec.ast", progress=True)  # off anyway: not a terminal
    assert len(rec.tables[48]) == 10


def test_empty_input_has_no_records() -> None:
    rec = read_recording(b"", "empty.ast")
    assert rec.n_records == 0 and not rec.invalid
