"""Reading the dataset's small text tables with errors that name the file and the line."""

from __future__ import annotations

from pathlib import Path

import numpy as np


class DatasetError(ValueError):
    """A missing or malformed file of a sequence on disk (the message names it)."""


def _is_header(line: str) -> bool:
    s = line.lstrip()
    return s.startswith("#") or not (s[:1].isdigit() or s[:1] in "+-.")


def read_rows(
    path: Path, min_cols: int, sep: str | None = ",", numeric_from: int | None = 0
) -> list[tuple[int, list[str]]]:
    """Rows of a text table as (line number, fields); a header line and blank lines
    are skipped. Raises DatasetError naming the file and line of a short row or of a
    field at or after column ``numeric_from`` (None: no check) that is not a number."""
    if not path.is_file():
        raise DatasetError(f"{path}: file not found")
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise DatasetError(f"{path}: cannot read: {exc}") from exc
    rows = []
    for lineno, line in enumerate(text.splitlines(), start=1):
        if not line.strip():
            continue
        if lineno == 1 and _is_header(line):
            continue
        if line.lstrip().startswith("#"):
            continue
        fields = [f.strip() for f in (line.split(sep) if sep else line.split())]
        if len(fields) < min_cols:
            raise DatasetError(
                f"{path}, line {lineno}: expected at least {min_cols} fields, got "
                f"{len(fields)}: {line.strip()!r}"
            )
        for f in fields[numeric_from:] if numeric_from is not None else ():
            try:
                float(f)
            except ValueError:
                raise DatasetError(
                    f"{path}, line {lineno}: {f!r} is not a number: {line.strip()!r}"
                ) from None
        rows.append((lineno, fields))
    return rows


def read_numeric(path: Path, min_cols: int, sep: str | None = ",") -> np.ndarray:
    """A numeric table (N, C) float64 (C = the first row's width, at least ``min_cols``)."""
    rows = read_rows(path, min_cols, sep)
    if not rows:
        return np.zeros((0, min_cols))
    width = len(rows[0][1])
    for lineno, fields in rows:
        if len(fields) != width:
            raise DatasetError(
                f"{path}, line {lineno}: expected {width} fields like line {rows[0][0]}, "
                f"got {len(fields)}"
            )
    return np.array([[float(f) for f in fields] for _, fields in rows], dtype=np.float64)


def read_timestamp_column(path: Path, rows: list[tuple[int, list[str]]]) -> np.ndarray:
    """The first column as int64 nanoseconds (integers or floats in the file)."""
    out = np.empty(len(rows), np.int64)
    for i, (lineno, fields) in enumerate(rows):
        f = fields[0]
        try:
            out[i] = int(f)
        except ValueError:
            try:
                out[i] = int(round(float(f)))
            except ValueError:
                raise DatasetError(f"{path}, line {lineno}: bad timestamp {f!r}") from None
    return out
