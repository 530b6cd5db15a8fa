"""The processes' output as log lines: what ``wavetele run`` writes to ``logs/<role>.log``, followed as it grows.

The processes' ``logging`` records reach the view on ``log/<role>`` (``wavetele.kit.logs``); this is
for what is printed outside logging (a foreign process, a crash's traceback): ``wavetele view
--logs DIR`` reads the new lines of each ``DIR/*.log`` a few times a second (``wavetele run``
sends each child's stdout and stderr to a file of its own, but no longer passes ``--logs``). A line becomes a ``foxglove.Log`` record named after its file, at the time it was read.
"""

from __future__ import annotations

import re
from collections.abc import Collection
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["LogTail"]

_LINE_END = re.compile(rb"\r\n|\n|\r")  # a progress line redrawn with \r is a line each time
READ_MAX = 64 << 10  # bytes taken from one file per poll: a flood is read over several polls, never all at once


@dataclass
class LogTail:
    """New complete lines of every ``*.log`` in ``folder``, each call from where the last one stopped."""

    folder: Path
    skip: Collection[str] = ()  # file stems to leave out (the view's own log: it would read its own lines forever)
    max_line: int = 2000  # longer lines are cut here
    _offsets: dict[Path, int] = field(default_factory=dict)
    _partial: dict[Path, bytes] = field(default_factory=dict)

    def poll(self) -> list[tuple[str, str]]:
        """``(name, line)`` of every line finished since the last call, file by file."""
        out: list[tuple[str, str]] = []
        try:
            paths = sorted(p for p in self.folder.glob("*.log") if p.stem not in self.skip)
        except OSError:
            return out
        for path in paths:
            out.extend((path.stem, line) for line in self._read(path))
        return out

    def _read(self, path: Path) -> list[str]:
        offset = self._offsets.get(path, 0)
        try:
            with path.open("rb") as f:
                size = f.seek(0, 2)
                if size < offset:  # replaced or truncated: start again
                    offset, self._partial[path] = 0, b""
                f.seek(offset)
                data = f.read(READ_MAX)
        except OSError:
            return []
        self._offsets[path] = offset + len(data)
        data = self._partial.get(path, b"") + data
        *lines, rest = _LINE_END.split(data)
        self._partial[path] = rest[-self.max_line * 4 :]
        return [t[: self.max_line] for raw in lines if (t := raw.decode("utf-8", errors="replace").strip())]
