"""File output that never leaves a half-written file behind."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike


@contextmanager
def atomic_output(path: Path | str) -> Iterator[Path]:
    """Yield a temporary path beside path; on success rename it onto path.

    The temporary file lives in the same folder so that the final os.replace is atomic.
    If the block raises, the temporary file is removed and path is left untouched.
    """
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        # mkstemp makes the file private (0600); give it the mode a plain open() would
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_text_atomic(path: Path, text: str) -> None:
    """Write text to path through a temporary file in the same folder, then rename."""
    with atomic_output(path) as tmp, open(tmp, "w", encoding="utf-8", newline="") as handle:
        handle.write(text)


def write_csv(path: Path | str, names: Sequence[str], columns: Sequence[ArrayLike]) -> None:
    """Write equally long columns as a CSV with a header row, atomically.

    Parameters
    ----------
    path : path of the CSV file
    names : column names, written as the header row
    columns : one 1-D array per name, all of the same length

    Raises
    ------
    ValueError
        If the number of names and columns differ or the columns differ in length.
    """
    if len(names) != len(columns):
        raise ValueError(f"write_csv: {len(names)} names but {len(columns)} columns")
    arrays = [np.asarray(c, dtype=float).ravel() for c in columns]
    lengths = {a.size for a in arrays}
    if len(lengths) > 1:
        raise ValueError(f"write_csv: columns differ in length: {sorted(lengths)}")
    table = np.column_stack(arrays)
    write_text_atomic(Path(path), csv_header(names) + csv_rows(table))


# 12 significant digits keep micrometre strokes and newton forces well above the solver's
# own accuracy while keeping the file readable
CSV_FORMAT = "%.12g"


def csv_header(names: Sequence[str]) -> str:
    """The header line of write_csv's file."""
    return ",".join(names) + "\n"


def csv_rows(table: ArrayLike) -> str:
    """The lines of write_csv's file for the rows of a 2-D table (np.savetxt's text)."""
    rows = np.asarray(table, dtype=float)
    line = ",".join([CSV_FORMAT] * rows.shape[1]) + "\n"
    return "".join([line % tuple(row) for row in rows.tolist()])


class CsvWriter:
    """A CSV file written block by block, then atomically: ``add`` formats rows as they
    come (a simulation's sink), ``write`` puts the whole text in place. Same text as
    write_csv's."""

    def __init__(self, path: Path | str, names: Sequence[str]) -> None:
        self.path = Path(path)
        self._parts = [csv_header(names)]

    def add(self, times: ArrayLike, outputs: ArrayLike) -> None:
        """Rows of (time, outputs...): times (k,), outputs (k, len(names) - 1)."""
        self._parts.append(csv_rows(np.column_stack([times, outputs])))

    def write(self) -> None:
        write_text_atomic(self.path, "".join(self._parts))
