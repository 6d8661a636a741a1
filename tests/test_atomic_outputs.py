"""Outputs are complete or absent: atomic writes, paths checked before any work, kill -9.

Truth: the bytes of earlier outputs, compared after failed and killed runs.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from mudeca.scenarios.io.checks import atomic_output, check_writable, write_text
from mudeca.scenarios.io.errors import InputError

CLI = [sys.executable, "-m", "mudeca.scenarios.cli"]


def test_atomic_output_replaces_only_a_complete_file(tmp_path: Path) -> None:
    p = tmp_path / "out.txt"
    p.write_text("old")
    with pytest.raises(RuntimeError), atomic_output(p) as tmp:
        tmp.write_text("half")
        raise RuntimeError("killed half way")
    assert p.read_text() == "old" and sorted(x.name for x in tmp_path.iterdir()) == ["out.txt"]
    write_text(p, "new")
    assert p.read_text() == "new" and sorted(x.name for x in tmp_path.iterdir()) == ["out.txt"]


def test_unwritable_paths_are_one_line_errors_before_any_work(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="no such folder"):
        check_writable(tmp_path / "nodir" / "h.csv")
    with pytest.raises(InputError, match="is a folder"):
        check_writable(tmp_path)
    check_writable(tmp_path / "fine.json", None)


@pytest.fixture(scope="module")
def sim(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("sim")
    subprocess.run([*CLI, "simulate", "shipborne", "--out", str(d)], check=True,
                   capture_output=True)
    return d


def test_estimate_with_a_bad_history_path_leaves_result_json_as_it_was(sim: Path,
                                                                      tmp_path: Path) -> None:
    out = tmp_path / "result.json"
    out.write_text('{"earlier": "result"}\n')
    before = out.read_bytes()
    r = subprocess.run([*CLI, "estimate", str(sim / "plots.csv"), "--sensors",
                        str(sim / "sensors.toml"), "--out", str(out), "--history",
                        str(tmp_path / "nodir" / "h.csv")], capture_output=True, text=True)
    assert r.returncode == 2 and "nodir" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert out.read_bytes() == before


@pytest.mark.slow
@pytest.mark.parametrize("command", ["fuse", "estimate"])
def test_kill_9_leaves_the_previous_output_or_the_whole_new_one(sim: Path, tmp_path: Path,
                                                                command: str) -> None:
    out = tmp_path / ("fused.csv" if command == "fuse" else "result.json")
    args = [*CLI, command, str(sim / "plots.csv"), "--sensors", str(sim / "sensors.toml"),
            "--out", str(out)]
    subprocess.run(args, check=True, capture_output=True)  # (numba compiles, once, on first use)
    t0 = time.perf_counter()
    subprocess.run(args, check=True, capture_output=True)
    full_time = time.perf_counter() - t0
    complete = out.read_bytes()
    old = b"an earlier output\n"
    seen = set()
    for frac in (0.5, 0.7, 0.8, 0.85, 0.9, 0.95, 0.98):
        out.write_bytes(old)
        proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        time.sleep(frac * full_time)
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        now = out.read_bytes()
        assert now in (old, complete), f"partial output after kill at {frac:.2f}"
        seen.add(now == complete)
        for stray in tmp_path.glob(f".{out.name}.*.tmp"):
            os.unlink(stray)  # a killed writer's temporary file: never the real name
    assert False in seen  # some kills did come before the rename
