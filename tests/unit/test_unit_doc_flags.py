"""Every flag a page shows on a ``wavetele …`` command line is one that command has.

Read from README.md and docs/*.md (code blocks and inline code) as text; the parser is the CLI's
own, so a renamed flag without its alias, or a page still naming an old spelling that was dropped,
fails here.
"""

from __future__ import annotations

import argparse
import re
import shlex
from pathlib import Path

import pytest

from wavetele.cli import build_parser

ROOT = Path(__file__).resolve().parents[2]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]


def _subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    return {n: p for a in parser._actions if isinstance(a, argparse._SubParsersAction) for n, p in a.choices.items()}


def _command_lines(text: str) -> list[str]:
    """``wavetele …`` command lines: code-block lines (``\\`` continuations joined) and inline code spans."""
    lines: list[str] = []
    in_block = False
    pending = ""
    for raw in text.splitlines():
        if raw.lstrip().startswith("```"):
            in_block = not in_block
            continue
        if in_block:
            line = pending + raw.strip()
            if line.endswith("\\"):
                pending = line[:-1] + " "
                continue
            pending = ""
            lines.append(line)
        else:
            lines += re.findall(r"`([^`]+)`", raw)
    out = []
    for line in lines:
        for part in re.split(r"\s*(?:&&|\|\||[|;&])\s*", line.split(" #", 1)[0]):
            m = re.search(r"(?:^|\s)wavetele\s+(.*)$", part.strip())
            if m:
                out.append(m.group(1))
    return out


def _flags_of(argv_text: str) -> tuple[list[str], list[str]]:
    """(command path, the option strings used) of one command line."""
    try:
        words = shlex.split(argv_text)
    except ValueError:
        words = argv_text.split()
    return words, [w.split("=", 1)[0] for w in words if re.match(r"^--?[A-Za-z]", w)]


def _cases() -> list[tuple[str, str]]:
    return [(page.name, line) for page in PAGES for line in _command_lines(page.read_text(encoding="utf-8"))]


CASES = _cases()


def test_the_pages_show_enough_command_lines_to_trust_the_parse():
    assert len(CASES) > 40
    assert any("--delay" in line for _, line in CASES) and any(" -o " in f" {line} " for _, line in CASES)


@pytest.mark.parametrize(("page", "line"), CASES, ids=[f"{p}: {line[:60]}" for p, line in CASES])
def test_every_flag_on_a_command_line_exists(page, line):
    words, flags = _flags_of(line)
    parser = build_parser()
    for word in words:  # walk down the subcommands the line names
        subs = _subparsers(parser)
        if word in subs:
            parser = subs[word]
        elif not word.startswith("-"):
            continue
        else:
            break
    known = {s for a in parser._actions for s in a.option_strings}
    unknown = [f for f in flags if f not in known]
    assert not unknown, f"{page}: `wavetele {line}` uses {unknown}, which `{parser.prog}` does not have"
