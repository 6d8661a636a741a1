"""Results: the estimate JSON (``result.json``, ``truth.json``) and the history CSV.

The contract's section 5: metres and degrees in the files, ``null`` for what the
data do not determine.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from mudeca.bias.relative import HISTORY_COLUMN
from mudeca.scenarios.io.checks import (
    PathArg,
    atomic_output,
    check_keys,
    describe,
    is_number,
    read_bytes,
    source_name,
    write_text,
)
from mudeca.scenarios.io.errors import InputError
from mudeca.scenarios.io.table_columns import num_col, strings
from mudeca.scenarios.io.table_text import read_csv_table
from mudeca.tracker.sensors import BIAS_COMPONENTS, COMPONENTS

#: Bias components beyond the polar three, present only where estimated (section 6).
EXTRA_COMPONENTS: tuple[str, ...] = BIAS_COMPONENTS[3:]

#: Their history columns (``time_bias``: ``time`` is the estimate's time), then their sigmas.
_EXTRA = tuple(HISTORY_COLUMN.get(c, c) for c in EXTRA_COMPONENTS)
EXTRA_HISTORY_COLUMNS: tuple[str, ...] = (*_EXTRA, *(f"sigma_{c}" for c in _EXTRA))

#: Columns of the estimate history CSV, in order.
HISTORY_COLUMNS: tuple[str, ...] = (
    "time",
    "sensor",
    "range",
    "azimuth",
    "elevation",
    "sigma_range",
    "sigma_azimuth",
    "sigma_elevation",
)


# --------------------------------------------------------------------------
# results: estimate JSON and history CSV (CONTRACT.md section 5)
# --------------------------------------------------------------------------

_RESULT_KEYS = ("reference", "estimator", "biases", "plots_used", "rejected")


def _clean_number(v: Any, what: str) -> float | None:
    """A JSON number or ``None``: NaN/inf and ``None`` become ``None``."""
    if v is None:
        return None
    if isinstance(v, bool | np.bool_) or not isinstance(v, int | float | np.integer | np.floating):
        raise TypeError(f"{what} must be a number or None (got {type(v).__name__})")
    x = float(v)
    return x if math.isfinite(x) else None


def _jsonable(obj: Any, what: str) -> Any:
    """``obj`` as plain JSON data (numpy scalars/arrays unpacked, NaN -> null)."""
    if isinstance(obj, np.ndarray):
        obj = obj.tolist()
    if isinstance(obj, np.generic):
        obj = obj.item()
    if obj is None or isinstance(obj, bool | str):
        return obj
    if isinstance(obj, int):
        return int(obj)
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, Mapping):
        return {str(k): _jsonable(v, f"{what}.{k}") for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_jsonable(v, f"{what}[{k}]") for k, v in enumerate(obj)]
    raise TypeError(f"{what}: cannot write {type(obj).__name__} to JSON")


def _clean_bias(sid: str, b: Mapping[str, Any]) -> dict[str, Any]:
    if not isinstance(b, Mapping):
        raise TypeError(f"biases[{sid!r}] must be a mapping")
    unknown = set(b) - {*BIAS_COMPONENTS, "sigma"}
    if unknown:
        raise ValueError(f"biases[{sid!r}]: unknown keys {sorted(unknown)}")
    for k in ("range", "azimuth", "sigma"):
        if k not in b:
            raise ValueError(f"biases[{sid!r}] needs {k!r}")
    sig = b["sigma"]
    if not isinstance(sig, Mapping):
        raise TypeError(f"biases[{sid!r}]['sigma'] must be a mapping")
    if set(sig) - set(BIAS_COMPONENTS) or not {"range", "azimuth"} <= set(sig):
        raise ValueError(f"biases[{sid!r}]['sigma'] needs keys range, azimuth[, elevation]")
    extra = [c for c in EXTRA_COMPONENTS if c in b]  # only when estimated (section 6)
    out: dict[str, Any] = {
        c: _clean_number(b.get(c), f"biases[{sid!r}][{c!r}]") for c in (*COMPONENTS, *extra)
    }
    out["sigma"] = {
        c: _clean_number(sig.get(c), f"biases[{sid!r}]['sigma'][{c!r}]")
        for c in (*COMPONENTS, *extra)
    }
    return out


def write_result_json(
    path: PathArg,
    reference: str,
    estimator: str,
    biases: Mapping[str, Mapping[str, Any]],
    plots_used: int,
    rejected: Sequence[Mapping[str, Any]],
    extra: Mapping[str, Any] | None = None,
) -> None:
    """Write the estimate JSON (CONTRACT.md section 5) -- also ``truth.json``.

    Parameters
    ----------
    path : str or path-like
        Output file.
    reference : str
        Reference sensor id; must be a key of ``biases``.
    estimator : str
        Estimator name (``ls``, ``gls``, ``ekf``, ... or ``truth``).
    biases : mapping
        ``{sensor_id: {"range": m, "azimuth": deg, "elevation": deg or None,
        "sigma": {"range": m, "azimuth": deg, "elevation": deg or None}}}``.
        ``elevation`` may be omitted (2-D sensor: written as ``null``).  NaN
        and inf are written as ``null`` (an undetermined component), never
        as NaN.
    plots_used : int
        Number of plots used.
    rejected : sequence of mapping
        ``{"row": line, "reason": str}`` (e.g. ``PlotTable.rejected``).
    extra : mapping, optional
        More top-level keys (the contract allows additions); must not clash
        with the schema's keys.

    Raises
    ------
    TypeError, ValueError
        The arguments do not fit the schema (a programming error, not user
        input).
    InputError
        The file cannot be written.
    """
    if not isinstance(reference, str) or reference not in biases:
        raise ValueError(f"reference {reference!r} must be a sensor id present in biases")
    if isinstance(plots_used, bool) or not isinstance(plots_used, int | np.integer):
        raise TypeError("plots_used must be an int")
    if plots_used < 0:
        raise ValueError("plots_used must be >= 0")
    rej = []
    for k, item in enumerate(rejected):
        if not isinstance(item, Mapping) or set(item) != {"row", "reason"}:
            raise ValueError(f"rejected[{k}] must be {{'row': int, 'reason': str}}")
        rej.append({"row": int(item["row"]), "reason": str(item["reason"])})
    doc: dict[str, Any] = {
        "reference": reference,
        "estimator": str(estimator),
        "biases": {str(sid): _clean_bias(str(sid), b) for sid, b in biases.items()},
        "plots_used": int(plots_used),
        "rejected": rej,
    }
    for k, v in (extra or {}).items():
        if k in doc:
            raise ValueError(f"extra key {k!r} clashes with the schema")
        doc[str(k)] = _jsonable(v, str(k))
    write_text(path, json.dumps(doc, indent=2, allow_nan=False) + "\n")


def _json_number(v: Any, src: str, key: str, nonneg: bool = False) -> float | None:
    if v is None:
        return None
    if not is_number(v):
        raise InputError(f"{src}: {key} must be a number or null (got {describe(v)})", key=key)
    x = float(v)
    if nonneg and x < 0.0:
        raise InputError(f"{src}: {key} must be >= 0 (got {x!r})", key=key)
    return x


def read_result_json(path: PathArg) -> dict[str, Any]:
    """Read and validate an estimate JSON (``result.json`` or ``truth.json``).

    Parameters
    ----------
    path : str or path-like
        The file.

    Returns
    -------
    dict
        ``{"reference", "estimator", "biases", "plots_used", "rejected", ...}``
        with numbers as floats and ``None`` for null; extra top-level keys and
        extra keys in a sensor's entry are kept as they are.

    Raises
    ------
    InputError
        Missing file, invalid JSON (with line and column; NaN/Infinity are
        not JSON), a missing key, a wrong type, a negative sigma, or a
        reference that is not among the biases.
    """
    src = source_name(path)
    raw = read_bytes(path)

    def no_constants(name: str) -> Any:
        raise InputError(f"{src}: {name} is not valid JSON (write null)", path=src)

    try:
        doc = json.loads(raw.decode("utf-8"), parse_constant=no_constants)
    except UnicodeDecodeError as err:
        raise InputError(f"{src}: not UTF-8 text (byte {err.start})", path=src) from None
    except json.JSONDecodeError as err:
        raise InputError(f"{src}: invalid JSON: {err}", path=src) from None
    if not isinstance(doc, dict):
        raise InputError(f"{src}: must be a JSON object (got {describe(doc)})", path=src)
    for k in _RESULT_KEYS:
        if k not in doc:
            raise InputError(f"{src}: missing key {k!r}", path=src, key=k)
    for k in ("reference", "estimator"):
        if not isinstance(doc[k], str) or not doc[k]:
            raise InputError(
                f"{src}: {k} must be a non-empty string (got {describe(doc[k])})",
                path=src,
                key=k,
            )
    pu = doc["plots_used"]
    if not isinstance(pu, int) or isinstance(pu, bool) or pu < 0:
        raise InputError(
            f"{src}: plots_used must be an integer >= 0 (got {describe(pu)})",
            path=src,
            key="plots_used",
        )
    biases = doc["biases"]
    if not isinstance(biases, dict) or not biases:
        raise InputError(f"{src}: biases must be a non-empty object", path=src, key="biases")
    out_b: dict[str, Any] = {}
    for sid, b in biases.items():
        key = f"biases.{sid}"
        if not isinstance(b, dict):
            raise InputError(f"{src}: {key} must be an object (got {describe(b)})", key=key)
        for c in (*COMPONENTS, "sigma"):
            if c not in b:
                raise InputError(f"{src}: {key} is missing {c!r}", path=src, key=f"{key}.{c}")
        entry = dict(b)
        extra = [c for c in EXTRA_COMPONENTS if c in b]  # (other additions are kept)
        for c in (*COMPONENTS, *extra):
            entry[c] = _json_number(b[c], src, f"{key}.{c}")
        sig = b["sigma"]
        if not isinstance(sig, dict):
            raise InputError(
                f"{src}: {key}.sigma must be an object (got {describe(sig)})", key=f"{key}.sigma"
            )
        check_keys(sig, (*COMPONENTS, *extra), src, prefix=f"{key}.sigma.")
        for c in (*COMPONENTS, *extra):
            if c not in sig:
                raise InputError(f"{src}: {key}.sigma is missing {c!r}", key=f"{key}.sigma.{c}")
        entry["sigma"] = {
            c: _json_number(sig[c], src, f"{key}.sigma.{c}", nonneg=True)
            for c in (*COMPONENTS, *extra)
        }
        out_b[sid] = entry
    if doc["reference"] not in out_b:
        raise InputError(
            f"{src}: reference {doc['reference']!r} is not among the biases",
            path=src,
            key="reference",
        )
    rej = doc["rejected"]
    if not isinstance(rej, list):
        raise InputError(f"{src}: rejected must be an array", path=src, key="rejected")
    for k, item in enumerate(rej):
        if (
            not isinstance(item, dict)
            or set(item) != {"row", "reason"}
            or not isinstance(item["row"], int)
            or isinstance(item["row"], bool)
            or not isinstance(item["reason"], str)
        ):
            raise InputError(
                f'{src}: rejected[{k}] must be {{"row": int, "reason": string}}',
                path=src,
                key=f"rejected[{k}]",
            )
    out = dict(doc)
    out["biases"] = out_b
    return out


def write_history_csv(path: PathArg, rows: pd.DataFrame | Any) -> None:
    """Write the estimate history CSV (CONTRACT.md section 5).

    Parameters
    ----------
    path : str or path-like
        Output file.
    rows : pandas.DataFrame or anything ``pandas.DataFrame`` accepts
        Exactly the columns :data:`HISTORY_COLUMNS` (any order; written in
        contract order): metres and degrees, one row per non-reference
        sensor per update.  NaN (a 2-D sensor's elevation, an undetermined
        component) is written as an empty cell.

    Raises
    ------
    ValueError
        Columns missing or extra (a programming error).
    InputError
        The file cannot be written.
    """
    df = rows if isinstance(rows, pd.DataFrame) else pd.DataFrame(rows)
    missing = [c for c in HISTORY_COLUMNS if c not in df.columns]
    extra = [c for c in df.columns if c not in HISTORY_COLUMNS + EXTRA_HISTORY_COLUMNS]
    if missing or extra:
        raise ValueError(
            f"history columns must be {list(HISTORY_COLUMNS)}: missing {missing}, extra {extra}"
        )
    # range gain and clock offset (section 6) only when some sensor estimates them
    order = [*HISTORY_COLUMNS[:5], *(c for c in EXTRA_HISTORY_COLUMNS[:2] if c in df.columns),
             *HISTORY_COLUMNS[5:], *(c for c in EXTRA_HISTORY_COLUMNS[2:] if c in df.columns)]
    out = df[order].copy()
    out["sensor"] = out["sensor"].astype(str)
    with atomic_output(path) as tmp:  # complete under its name, or not there
        out.to_csv(tmp, index=False, na_rep="")


def read_history_csv(path: PathArg) -> pd.DataFrame:
    """Read and validate an estimate history CSV.

    Parameters
    ----------
    path : str or path-like
        The file (``--history`` output or ``truth_history.csv``).

    Returns
    -------
    pandas.DataFrame
        The :data:`HISTORY_COLUMNS` first (``sensor`` as strings, the rest
        floats with NaN for empty cells), then any further columns as read.

    Raises
    ------
    InputError
        Missing file or column; a row with an empty sensor, a non-finite
        time, or a non-numeric value (naming its line).
    """
    src = source_name(path)
    if Path(path).suffix.lower() != ".csv":
        raise InputError(f"{src}: a history file must be .csv", path=src)
    raw = read_bytes(path)
    read = read_csv_table(raw, src)
    df, line = read.frame, read.line
    if read.not_utf8:
        ln = min(read.not_utf8)
        raise InputError(f"{src}: line {ln}: {read.not_utf8[ln]}", path=src, line=ln)
    for c in HISTORY_COLUMNS:
        if c not in df.columns:
            raise InputError(f"{src}: missing required column {c!r}", path=src, key=c)
    sensor, smiss = strings(df["sensor"])
    if smiss.any():
        i = int(np.argmax(smiss))
        raise InputError(f"{src}: line {line[i]}: sensor is empty", path=src, line=int(line[i]))
    out = df.copy()
    out["sensor"] = sensor.astype(str) if len(df) else df["sensor"].astype(object)
    for c in HISTORY_COLUMNS[2:] + ("time",):
        col = num_col(df, c, src)
        check: Callable[[int], str | None] = (
            col.problem if c == "time" else (lambda i, col=col: col.problem(i, True))
        )
        bad = col.notnum | (~col.finite if c == "time" else np.isinf(col.values))
        if bad.any():
            i = int(np.argmax(bad))
            raise InputError(
                f"{src}: line {line[i]}: {check(i)}", path=src, line=int(line[i]), key=c
            )
        out[c] = col.values
    rest = [c for c in out.columns if c not in HISTORY_COLUMNS]
    return out[list(HISTORY_COLUMNS) + rest]
