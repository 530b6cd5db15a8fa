"""``wavetele recover BROKEN.mcap -o FIXED.mcap``: rebuild a valid, indexed file from an unfinished one.

A recorder killed with SIGKILL (or stopped by a full disk) leaves no summary, index or
footer, and usually a half-written last chunk. Every record before the break is read back
(chunk CRCs checked) and written to a new file with its summary, so all messages up to the
recorder's last flush (about one second before the kill) are kept. The original is not changed.
"""

from __future__ import annotations

from pathlib import Path

from wavetele.kit.lazy import LazyCommand

__all__ = ["register"]


def register(sub) -> None:
    p = sub.add_parser("recover", help="rebuild a valid MCAP file from one whose recorder was killed", description=__doc__)
    p.add_argument("file", type=Path, help="the unfinished MCAP file (left unchanged)")
    p.add_argument("-o", "--out", type=Path, metavar="FILE", help="the rebuilt MCAP file (one file; default: <file>-fixed.mcap)")
    p.set_defaults(func=LazyCommand("wavetele.recording.recover:main"))
