"""mudeca.scenarios.io.asterix: EUROCONTROL ASTERIX recordings in and out (CONTRACT.md section 6).

Built on libasterix (pure Python, MIT), which parses and builds the records;
this package chooses the editions and units (``specs``), reads and checks
single items (``fields``), splits a byte stream into data blocks and records
with their byte offsets (``blocks``), maps each category's record to the
fields mudeca uses and back (``cat048`` target reports, ``cat034`` north
markers, ``cat021`` ADS-B reports), decodes a whole recording (``reader``),
turns it into the plots table (``convert``), maps SAC/SIC to sensors
(``sources``) and writes a plots table as a recording (``writer``).
"""

from mudeca.scenarios.io.asterix.convert import (
    ADSB_COLUMNS,
    CONVERT_COLUMNS,
    ConvertSummary,
    recording_to_plots,
    summary_lines,
    unix_midnight,
)
from mudeca.scenarios.io.asterix.reader import Recording, read_recording
from mudeca.scenarios.io.asterix.sources import assign_sources, source_map
from mudeca.scenarios.io.asterix.writer import encode_plots, write_recording

__all__ = [
    "ADSB_COLUMNS",
    "CONVERT_COLUMNS",
    "ConvertSummary",
    "Recording",
    "assign_sources",
    "encode_plots",
    "read_recording",
    "recording_to_plots",
    "source_map",
    "summary_lines",
    "unix_midnight",
    "write_recording",
]
