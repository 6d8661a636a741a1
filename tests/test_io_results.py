"""Estimate JSON and history CSV (CONTRACT.md section 5)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest

from mudeca.scenarios.io import (
    HISTORY_COLUMNS,
    read_history_csv,
    read_result_json,
    write_history_csv,
    write_result_json,
)
from mudeca.scenarios.io.errors import InputError


def assert_input_error(excinfo: pytest.ExceptionInfo[InputError], *parts: str) -> str:
    msg = str(excinfo.value)
    assert "\n" not in msg and msg == msg.strip()
    for p in parts:
        assert p in msg, f"{p!r} not in {msg!r}"
    return msg


def biases() -> dict[str, dict[str, Any]]:
    return {
        "R1": {
            "range": np.float64(152.3),
            "azimuth": 0.412,
            "elevation": -0.231,
            "sigma": {"range": 1.1, "azimuth": np.float32(0.004), "elevation": 0.005},
        },
        "R2": {
            "range": 0.0,
            "azimuth": 0.0,
            "elevation": 0.0,
            "sigma": {"range": 0.0, "azimuth": 0.0, "elevation": 0.0},
        },
        "R3": {  # 2-D radar, elevation omitted; undetermined azimuth as NaN
            "range": -20.0,
            "azimuth": float("nan"),
            "sigma": {"range": 2.0, "azimuth": np.inf},
        },
    }


def test_result_round_trip(tmp_path: Path) -> None:
    p = tmp_path / "result.json"
    rejected = [{"row": 17, "reason": "range must be > 0 (got -5.0)"}]
    write_result_json(
        p, "R2", "ls", biases(), np.int64(11873), rejected, extra={"iterations": np.int64(5)}
    )
    text = p.read_text()
    assert "NaN" not in text and "Infinity" not in text
    doc = json.loads(text)
    assert list(doc)[:5] == ["reference", "estimator", "biases", "plots_used", "rejected"]
    assert doc["iterations"] == 5
    assert doc["biases"]["R3"] == {
        "range": -20.0,
        "azimuth": None,
        "elevation": None,
        "sigma": {"range": 2.0, "azimuth": None, "elevation": None},
    }
    back = read_result_json(p)
    assert back["reference"] == "R2" and back["estimator"] == "ls"
    assert back["plots_used"] == 11873 and back["rejected"] == rejected
    assert back["biases"]["R1"]["range"] == 152.3
    assert back["biases"]["R1"]["sigma"]["azimuth"] == pytest.approx(0.004)
    assert set(back["biases"]) == {"R1", "R2", "R3"}


def test_result_writer_rejects_bad_arguments(tmp_path: Path) -> None:
    p = tmp_path / "result.json"
    with pytest.raises(ValueError, match="reference"):
        write_result_json(p, "R9", "ls", biases(), 1, [])
    with pytest.raises(ValueError, match="clashes"):
        write_result_json(p, "R2", "ls", biases(), 1, [], extra={"biases": 1})
    b = biases()
    del b["R1"]["sigma"]
    with pytest.raises(ValueError, match="sigma"):
        write_result_json(p, "R2", "ls", b, 1, [])
    b = biases()
    b["R1"]["range"] = "152"
    with pytest.raises(TypeError):
        write_result_json(p, "R2", "ls", b, 1, [])
    with pytest.raises(ValueError, match="rejected"):
        write_result_json(p, "R2", "ls", biases(), 1, [{"line": 3}])
    with pytest.raises(InputError) as excinfo:
        write_result_json(tmp_path / "no" / "dir.json", "R2", "ls", biases(), 1, [])
    assert_input_error(excinfo, "dir.json", "cannot write")


def _good() -> dict[str, Any]:
    return {
        "reference": "R2",
        "estimator": "gls",
        "biases": {
            "R1": {
                "range": 1.0,
                "azimuth": 0.1,
                "elevation": None,
                "sigma": {"range": 0.5, "azimuth": 0.01, "elevation": None},
            },
            "R2": {
                "range": 0.0,
                "azimuth": 0.0,
                "elevation": 0.0,
                "sigma": {"range": 0.0, "azimuth": 0.0, "elevation": 0.0},
            },
        },
        "plots_used": 10,
        "rejected": [],
    }


def _mutated(path: str, value: Any = ..., delete: bool = False) -> dict[str, Any]:
    doc = _good()
    keys = path.split(".")
    obj: Any = doc
    for k in keys[:-1]:
        obj = obj[k]
    if delete:
        del obj[keys[-1]]
    else:
        obj[keys[-1]] = value
    return doc


BAD_RESULTS = {
    "no_reference": (_mutated("reference", delete=True), "missing key 'reference'"),
    "no_biases": (_mutated("biases", delete=True), "missing key 'biases'"),
    "reference_type": (_mutated("reference", 2), "reference must be a non-empty string"),
    "reference_absent": (_mutated("reference", "R7"), "reference 'R7' is not among"),
    "plots_used_float": (_mutated("plots_used", 1.5), "plots_used must be an integer"),
    "plots_used_negative": (_mutated("plots_used", -1), "plots_used"),
    "bias_string": (_mutated("biases.R1.range", "1"), "biases.R1.range must be a number or null"),
    "bias_missing_elevation": (
        _mutated("biases.R1.elevation", delete=True),
        "biases.R1 is missing 'elevation'",
    ),
    "sigma_negative": (
        _mutated("biases.R1.sigma.range", -1.0),
        "biases.R1.sigma.range must be >= 0",
    ),
    "sigma_unknown": (
        _mutated("biases.R1.sigma.rnage", 1.0),
        "unknown key 'biases.R1.sigma.rnage'",
    ),
    "sigma_missing": (_mutated("biases.R1.sigma.azimuth", delete=True), "biases.R1.sigma"),
    "rejected_type": (_mutated("rejected", {}), "rejected must be an array"),
    "rejected_item": (_mutated("rejected", [{"row": "3", "reason": "x"}]), "rejected[0]"),
}


@pytest.mark.parametrize("case", sorted(BAD_RESULTS))
def test_result_reader_validation(tmp_path: Path, case: str) -> None:
    doc, part = BAD_RESULTS[case]
    p = tmp_path / "result.json"
    p.write_text(json.dumps(doc))
    with pytest.raises(InputError) as excinfo:
        read_result_json(p)
    assert_input_error(excinfo, "result.json", part)


def test_result_reader_syntax(tmp_path: Path) -> None:
    p = tmp_path / "result.json"
    p.write_text('{\n  "reference": "R2",\n  "estimator": \n}\n')
    with pytest.raises(InputError) as excinfo:
        read_result_json(p)
    assert_input_error(excinfo, "result.json", "invalid JSON", "line 4")
    p.write_text(json.dumps(_good()).replace('"range": 1.0', '"range": NaN'))
    with pytest.raises(InputError) as excinfo:
        read_result_json(p)
    assert_input_error(excinfo, "result.json", "NaN", "null")
    with pytest.raises(InputError) as excinfo:
        read_result_json(tmp_path / "truth.json")
    assert_input_error(excinfo, "truth.json", "no such file")


def test_result_reader_keeps_additions(tmp_path: Path) -> None:
    doc = _good()
    doc["warnings"] = ["R1 elevation undetermined"]
    doc["biases"]["R1"]["determined"] = [True, True, False]
    p = tmp_path / "result.json"
    p.write_text(json.dumps(doc))
    back = read_result_json(p)
    assert back["warnings"] == doc["warnings"]
    assert back["biases"]["R1"]["determined"] == [True, True, False]


def _history() -> pd.DataFrame:
    return pd.DataFrame(
        {
            "sigma_elevation": [0.01, np.nan, 0.02],
            "time": [1.0, 1.0, 2.5],
            "sensor": ["R1", "R3", "R1"],
            "range": [150.0, -20.0, 151.25],
            "azimuth": [0.4, 0.1, 0.41],
            "elevation": [-0.2, np.nan, -0.21],
            "sigma_range": [2.0, 3.0, 1.5],
            "sigma_azimuth": [0.01, 0.02, 0.009],
        }
    )


def test_history_round_trip(tmp_path: Path) -> None:
    p = tmp_path / "history.csv"
    write_history_csv(p, _history())
    lines = p.read_text().splitlines()
    assert lines[0] == ",".join(HISTORY_COLUMNS)
    assert lines[2] == "1.0,R3,-20.0,0.1,,3.0,0.02,"  # empty elevation for a 2-D sensor
    back = read_history_csv(p)
    assert tuple(back.columns) == HISTORY_COLUMNS
    pd.testing.assert_frame_equal(
        back.astype({"sensor": object}),
        _history()[list(HISTORY_COLUMNS)].astype({"sensor": object}),
    )


def test_history_writer_columns(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="missing"):
        write_history_csv(tmp_path / "h.csv", _history().drop(columns="sigma_range"))
    with pytest.raises(ValueError, match="extra"):
        write_history_csv(tmp_path / "h.csv", _history().assign(iteration=1))


def test_history_reader_validation(tmp_path: Path) -> None:
    p = tmp_path / "history.csv"
    write_history_csv(p, _history())
    text = p.read_text()
    (tmp_path / "a.csv").write_text(text.replace(",sigma_elevation", ",sigma_elev"))
    with pytest.raises(InputError) as excinfo:
        read_history_csv(tmp_path / "a.csv")
    assert_input_error(excinfo, "a.csv", "missing required column 'sigma_elevation'")
    (tmp_path / "b.csv").write_text(text.replace("151.25", "lots"))
    with pytest.raises(InputError) as excinfo:
        read_history_csv(tmp_path / "b.csv")
    assert_input_error(excinfo, "b.csv: line 4: range is not a number ('lots')")
    (tmp_path / "c.csv").write_text(text.replace("2.5,R1", ",R1"))
    with pytest.raises(InputError) as excinfo:
        read_history_csv(tmp_path / "c.csv")
    assert_input_error(excinfo, "c.csv: line 4: time is empty")
    (tmp_path / "d.csv").write_text(text.replace(",R3,", ",,"))
    with pytest.raises(InputError) as excinfo:
        read_history_csv(tmp_path / "d.csv")
    assert_input_error(excinfo, "d.csv: line 3: sensor is empty")
    (tmp_path / "e.csv").write_text(",".join(HISTORY_COLUMNS) + "\n")
    empty = read_history_csv(tmp_path / "e.csv")
    assert len(empty) == 0 and tuple(empty.columns) == HISTORY_COLUMNS
