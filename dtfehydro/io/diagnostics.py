"""diagnostics.csv and run.log: written by append only.

- A fresh run creates diagnostics.csv with its header row (the file is new: the run
  directory held no run, or ``--overwrite`` cleared it).
- A restart rebuilds it from the rows up to the checkpoint's step (rows written after the
  checkpoint by the interrupted segment are dropped, and so are malformed rows: a torn last
  line, NUL bytes, a wrong number of fields) into ``diagnostics.csv.tmp``, fsyncs it and
  renames it over diagnostics.csv.  The old file is never truncated in place: a kill at any
  moment leaves either the old file or the rebuilt one.
- Then rows are appended (one flush per row).  A failed write (disk full) raises
  :class:`~dtfehydro.io.safewrite.OutputWriteError` naming the file.

:class:`RunLogHandler` is the run.log handler: a write error (disk full) is reported once,
on one line, instead of logging's traceback per record.
"""
from __future__ import annotations

import csv
import io
import logging
import sys
from pathlib import Path

from dtfehydro.io.safewrite import OutputWriteError, atomic_write

log = logging.getLogger("dtfehydro")


def _good_rows(path: Path, columns: list[str], resume_step: int) -> list[list[str]]:
    """Rows of ``path`` with step <= resume_step, well-formed, in file order."""
    try:
        text = path.read_bytes().decode("utf-8", errors="replace")
    except FileNotFoundError:
        return []
    lines = text.split("\n")
    if lines and lines[-1] != "":
        lines = lines[:-1]               # a torn last line (no newline): dropped
    rows, header = [], None
    for rec in csv.reader(io.StringIO("\n".join(lines) + "\n")):
        if header is None:
            header = rec
            continue
        if "\x00" in "".join(rec) or len(rec) != len(header):
            continue
        r = dict(zip(header, rec))
        step = r.get("step", "")
        if not step.isdigit() or int(step) > resume_step:
            continue
        rows.append([r.get(c, "") for c in columns])
    return rows


class DiagnosticsWriter:
    """Append-only writer of diagnostics.csv (see the module docstring)."""

    def __init__(self, path, columns: list[str], resume_step: int | None = None):
        self.path = Path(path)
        self.columns = list(columns)
        if resume_step is None or not self.path.exists():
            kept = []
        else:
            kept = _good_rows(self.path, self.columns, resume_step)
        if resume_step is not None or not self.path.exists():
            buf = io.StringIO()
            w = csv.writer(buf, lineterminator="\r\n")   # csv's default, as before
            w.writerow(self.columns)
            w.writerows(kept)
            data = buf.getvalue().encode()
            atomic_write(self.path, lambda: data)
        try:
            self._f = open(self.path, "a", newline="")
        except OSError as exc:
            raise OutputWriteError(self.path, exc) from None
        self._w = csv.DictWriter(self._f, fieldnames=self.columns, restval="",
                                 extrasaction="ignore")

    def write(self, row: dict) -> None:
        try:
            self._w.writerow(row)
            self._f.flush()
        except OSError as exc:
            raise OutputWriteError(self.path, exc) from None

    def close(self) -> None:
        f, self._f = self._f, None
        if f is None:
            return
        try:
            f.close()
        except OSError as exc:     # a full disk at the last flush: reported, not raised
            log.error("%s", OutputWriteError(self.path, exc))


class RunLogHandler(logging.FileHandler):
    """run.log, appended to; a write error is reported once on stderr, in one line."""

    def __init__(self, path):
        super().__init__(path, mode="a")
        self._failed = False

    def handleError(self, record):
        if not self._failed:
            self._failed = True
            exc = sys.exc_info()[1]
            if isinstance(exc, OSError):
                msg = str(OutputWriteError(self.baseFilename, exc))
            else:
                msg = f"cannot write {self.baseFilename}: {exc}"
            try:
                sys.stderr.write(f"dtfehydro: warning: {msg}\n")
            except Exception:
                pass
