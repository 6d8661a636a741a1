"""mudeca.scenarios.io: the file formats, validated at the boundary (the contract's sections 3-5).

``sensors`` (the sensors TOML), ``plots`` (the plots table, CSV or Parquet), ``results``
(the estimate JSON and the history CSV), ``fused`` (the ``fuse`` output table),
``checks`` (shared one-line-error checks) and ``errors`` (:class:`InputError`,
:class:`InputWarning`).  Under ``plots``: ``table_text`` (a CSV's bytes: encoding,
delimiter, the exact text of its cells), ``table_columns`` (typed access to columns) and
``plot_checks`` (physical limits, duplicate rows, epochs).  Streaming (``estimate`` and
``fuse`` on recordings of any length): ``plot_stream`` (the table read and validated in
chunks), ``plot_chunks`` (the checks that span chunks), ``time_batches`` (the reorder
buffer that hands plots to the loop in time order), ``stream_loop`` (the closed loop fed
from the chunks), ``fused_writer`` (``fuse``'s table written in chunks: Parquet row groups
or CSV by ``csv_text``, a fast writer of what pandas writes, its floats' text by
``float_text``) and ``progress`` (the commands' progress bars).  What the readers return
is in computation units (metres, radians) and trusted downstream.
"""

from mudeca.scenarios.io.errors import InputError, InputWarning
from mudeca.scenarios.io.fused import fused_table
from mudeca.scenarios.io.plots import (
    PLOT_COLUMNS_REQUIRED,
    PlotTable,
    column_labels,
    read_plots,
    write_plots,
)
from mudeca.scenarios.io.results import (
    HISTORY_COLUMNS,
    read_history_csv,
    read_result_json,
    write_history_csv,
    write_result_json,
)
from mudeca.scenarios.io.sensors import (
    SENSOR_KEYS,
    parse_frame,
    parse_sensor_table,
    read_sensors,
    resolve_origin,
    sensors_from_dict,
    sensors_to_dict,
    write_sensors,
)

__all__ = [
    "HISTORY_COLUMNS",
    "PLOT_COLUMNS_REQUIRED",
    "SENSOR_KEYS",
    "InputError",
    "InputWarning",
    "PlotTable",
    "column_labels",
    "fused_table",
    "parse_frame",
    "parse_sensor_table",
    "read_history_csv",
    "read_plots",
    "read_result_json",
    "read_sensors",
    "resolve_origin",
    "sensors_from_dict",
    "sensors_to_dict",
    "write_history_csv",
    "write_plots",
    "write_result_json",
    "write_sensors",
]
