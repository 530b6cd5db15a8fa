"""Opening recordings: every failure names the file and says what to do about it.

A recorder killed with SIGKILL (or a full disk) leaves a file without summary and footer:
``make_reader`` cannot index it, but its records up to the break are intact. Readers
here refuse such a file with the command that rebuilds it; :func:`salvage` reads
record by record up to the break, which is what ``wavetele recover`` writes back out.
"""

from __future__ import annotations

import contextlib
import os
import struct
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import zstandard
from mcap.exceptions import McapError
from mcap.reader import SeekingReader
from mcap.records import Footer, McapRecord
from mcap.stream_reader import MAGIC_SIZE, StreamReader
from mcap.summary import Summary

from wavetele.common.config import ConfigError

__all__ = ["MAGIC", "RecordingError", "SalvageReport", "guard", "open_indexed", "recover_hint", "salvage"]

MAGIC = b"\x89MCAP0\r\n"
# what the mcap library raises for damaged bytes: its own errors (EndOfFile, bad records), short
# struct reads, CRC mismatches (ValueError), failed decompression (zstd; lz4 raises RuntimeError)
DAMAGE = (McapError, struct.error, ValueError, zstandard.ZstdError, RuntimeError)


class RecordingError(ConfigError):
    """A recording that cannot be read as asked (missing, not MCAP, truncated, corrupt)."""

    def __init__(self, path: str | Path, message: str):
        super().__init__(str(path), "", message)


def recover_hint(path: str | Path) -> str:
    p = Path(path)
    return f"rebuild it with: wavetele recover {p} -o {p.with_name(p.stem + '-fixed.mcap')}"


def _check_file(path: Path) -> None:
    if not path.exists():
        raise RecordingError(path, "no such file")
    if path.is_dir():
        raise RecordingError(path, "is a directory, not an MCAP file")
    size = path.stat().st_size
    with path.open("rb") as f:
        head = f.read(MAGIC_SIZE)
        if head != MAGIC:
            what = "empty file" if size == 0 else "no MCAP magic at the start"
            raise RecordingError(path, f"not an MCAP file ({what})")
        f.seek(max(0, size - MAGIC_SIZE))
        if size < 2 * MAGIC_SIZE or f.read(MAGIC_SIZE) != MAGIC:
            raise RecordingError(
                path,
                "truncated MCAP: no footer or summary (the recorder was killed or the disk filled "
                f"before it finished); {recover_hint(path)}",
            )


@contextlib.contextmanager
def open_indexed(path: str | Path) -> Iterator[tuple[SeekingReader, Summary]]:
    """A seeking reader and the file's summary, or a :class:`RecordingError` that says how to fix it."""
    path = Path(path)
    _check_file(path)
    with path.open("rb") as f:
        reader = SeekingReader(f, validate_crcs=True)
        try:
            summary = reader.get_summary()
        except DAMAGE as exc:
            raise RecordingError(path, f"corrupt MCAP summary ({exc.__class__.__name__}: {exc}); {recover_hint(path)}") from None
        if summary is None or summary.statistics is None:
            raise RecordingError(path, f"MCAP file without summary or statistics; {recover_hint(path)}")
        yield reader, summary


def guard(path: str | Path, records: Iterator) -> Iterator:
    """Re-raise read errors in the middle of a file (bad chunk, CRC) as a :class:`RecordingError`."""
    try:
        yield from records
    except RecordingError:
        raise
    except DAMAGE as exc:
        raise RecordingError(path, f"unreadable data ({exc.__class__.__name__}: {exc}); {recover_hint(path)}") from None


@dataclass
class SalvageReport:
    size_bytes: int = 0
    good_bytes: int = 0  # offset just past the last record read whole
    finished: bool = False  # the file had its footer (nothing was lost)
    stopped_by: str = ""  # why reading stopped early


def salvage(path: str | Path, report: SalvageReport) -> Iterator[McapRecord]:
    """Every record readable from the start of the file, chunks broken up, CRCs checked, up to the first break."""
    path = Path(path)
    if not path.exists():
        raise RecordingError(path, "no such file")
    report.size_bytes = os.path.getsize(path)
    with path.open("rb") as f:
        if f.read(MAGIC_SIZE) != MAGIC:
            raise RecordingError(path, "not an MCAP file (no MCAP magic at the start): nothing to recover")
        f.seek(0)
        stream = StreamReader(f, validate_crcs=True, record_size_limit=report.size_bytes)
        records = stream.records
        while True:
            try:
                record = next(records)
            except StopIteration:
                report.good_bytes = report.size_bytes
                return
            except Exception as exc:  # any break: short read, bad length, failed decompression or CRC
                report.stopped_by = f"{exc.__class__.__name__}: {exc}" if str(exc) else exc.__class__.__name__
                return
            report.good_bytes = f.tell()
            if isinstance(record, Footer):
                report.finished = True
            yield record
