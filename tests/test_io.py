"""Atomic file output: complete files or none, never a half-written one."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from isolator_tmm.io import CsvWriter, atomic_output, write_csv, write_text_atomic


def test_write_csv_writes_header_and_rows(tmp_path: Path) -> None:
    path = tmp_path / "r.csv"
    write_csv(path, ["time", "a"], [np.array([0.0, 0.5]), [1.25, -3e-7]])
    assert path.read_text(encoding="utf-8") == "time,a\n0,1.25\n0.5,-3e-07\n"
    assert [p.name for p in tmp_path.iterdir()] == ["r.csv"]


def test_write_csv_keeps_twelve_significant_digits(tmp_path: Path) -> None:
    path = tmp_path / "r.csv"
    values = np.array([0.0911738069175299, -0.000387390386408535])
    write_csv(path, ["v"], [values])
    assert np.loadtxt(path, skiprows=1) == pytest.approx(values, rel=1e-11)


@pytest.mark.parametrize(("names", "columns"), [
    (["a", "b"], [[1.0, 2.0]]),
    (["a", "b"], [[1.0, 2.0], [1.0]]),
], ids=["names vs columns", "column lengths"])
def test_write_csv_refuses_mismatch_and_leaves_old_file(
        tmp_path: Path, names: list[str], columns: list[list[float]]) -> None:
    path = tmp_path / "r.csv"
    path.write_text("old\n", encoding="utf-8")
    with pytest.raises(ValueError, match="write_csv"):
        write_csv(path, names, columns)
    assert path.read_text(encoding="utf-8") == "old\n"
    assert [p.name for p in tmp_path.iterdir()] == ["r.csv"]


def test_atomic_output_failure_leaves_no_file(tmp_path: Path) -> None:
    path = tmp_path / "fig.png"
    with pytest.raises(RuntimeError), atomic_output(path) as tmp:
        tmp.write_bytes(b"half")
        raise RuntimeError("renderer died")
    assert list(tmp_path.iterdir()) == []


def test_write_text_atomic_replaces_whole_file(tmp_path: Path) -> None:
    path = tmp_path / "m.toml"
    write_text_atomic(path, "a = 1\n" * 100)
    write_text_atomic(path, "b = 2\n")
    assert path.read_text(encoding="utf-8") == "b = 2\n"
    assert [p.name for p in tmp_path.iterdir()] == ["m.toml"]


def test_atomic_output_gets_the_mode_of_a_plainly_created_file(tmp_path: Path) -> None:
    import os
    import stat

    from isolator_tmm.io import write_text_atomic

    plain = tmp_path / "plain.txt"
    plain.write_text("x")
    write_text_atomic(tmp_path / "atomic.txt", "x")
    mode = stat.S_IMODE(os.stat(tmp_path / "atomic.txt").st_mode)
    assert mode == stat.S_IMODE(os.stat(plain).st_mode)


def test_csv_writer_gives_write_csv_text(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    times, outputs = np.linspace(0.0, 1.0, 9), rng.normal(size=(9, 2)) * 1e-4
    write_csv(tmp_path / "whole.csv", ["time", "a", "b"], [times, *outputs.T])
    writer = CsvWriter(tmp_path / "blocks.csv", ["time", "a", "b"])
    for lo, hi in ((0, 1), (1, 5), (5, 9)):
        writer.add(times[lo:hi], outputs[lo:hi])
    assert not (tmp_path / "blocks.csv").exists()      # nothing on disk before write()
    writer.write()
    assert (tmp_path / "blocks.csv").read_text() == (tmp_path / "whole.csv").read_text()
    # and write_csv's text is numpy's own savetxt of the same table
    expected = "time,a,b\n" + "".join(
        ",".join(f"{v:.12g}" for v in row) + "\n" for row in np.column_stack([times, outputs]))
    assert (tmp_path / "whole.csv").read_text() == expected
