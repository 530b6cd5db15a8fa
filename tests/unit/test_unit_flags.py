"""The field's spellings are the same flags as the old ones: Zenoh's -e/-l, ros2 bag's replay flags, -o/--out.

Parsed with the CLI's own parser; where a spelling would collide (``-m``, ``-c``, replay's ``-l``),
the decision is checked too, so changing it is a decision, not an accident.
"""

from __future__ import annotations

import argparse
import json

import pytest

from wavetele.cli import build_parser


def _parse(*argv: str) -> argparse.Namespace:
    return build_parser().parse_args(list(argv))


def _same(a: argparse.Namespace, b: argparse.Namespace) -> None:
    da, db = dict(vars(a)), dict(vars(b))
    assert da.pop("func").target == db.pop("func").target
    assert da == db


@pytest.mark.parametrize("command", [["master"], ["slave"], ["netem"], ["record"], ["router"]])
def test_zenoh_short_flags_are_the_long_ones(command):
    short = _parse(*command, "-e", "tcp/10.0.0.2:7447", "-l", "tcp/10.0.0.1:0", "-e", "tcp/h:1")
    long = _parse(*command, "--connect", "tcp/10.0.0.2:7447", "--listen", "tcp/10.0.0.1:0", "--connect", "tcp/h:1")
    _same(short, long)
    assert short.connect == ["tcp/10.0.0.2:7447", "tcp/h:1"] and short.listen == ["tcp/10.0.0.1:0"]


@pytest.mark.parametrize("command", [["master"], ["netem"], ["record"], ["replay", "x.mcap"]])
def test_zenoh_mode_and_config_have_no_short_flag_anywhere(command):
    """-m would be the control mode on the stations and -c netem's network file: neither means Zenoh here."""
    parser = build_parser()
    with pytest.raises(SystemExit):
        parser.parse_args([*command, "-m", "client"])
    with pytest.raises(SystemExit):
        parser.parse_args([*command, "-c", "zenoh.json5"])


def test_replay_speaks_ros2_bag_play_and_keeps_the_old_spellings():
    new = _parse("replay", "x.mcap", "-r", "2", "-l", "--start-offset", "1.5", "--playback-duration", "3", "--include", "a")
    old = _parse("replay", "x.mcap", "--rate", "2", "--loop", "--start", "1.5", "--duration", "3", "--keys", "a")
    _same(new, old)
    assert (new.rate, new.loop, new.start, new.duration, new.keys) == (2.0, True, 1.5, 3.0, ["a"])
    assert _parse("replay", "x.mcap", "--listen", "tcp/h:1").listen == ["tcp/h:1"]  # -l is the loop here


def test_record_short_flags():
    _same(_parse("record", "-o", "r.mcap", "-a"), _parse("record", "--out", "r.mcap", "--all-keys"))
    with pytest.raises(SystemExit):  # --all-keys is --include '**': not both
        _parse("record", "-a", "--include", "state/*")


def _leaves(parser: argparse.ArgumentParser, path: tuple[str, ...] = ()):
    subs = {n: p for a in parser._actions if isinstance(a, argparse._SubParsersAction) for n, p in a.choices.items()}
    if not subs:
        yield path, parser
    for name, sub in subs.items():
        yield from _leaves(sub, (*path, name))


def test_out_is_o_everywhere_and_its_help_says_folder_or_file():
    seen = 0
    for path, parser in _leaves(build_parser()):
        for action in parser._actions:
            if "--out" in action.option_strings:
                seen += 1
                assert "-o" in action.option_strings, f"wavetele {' '.join(path)}: --out without -o"
                folder = action.metavar == "DIR" and "folder" in action.help
                file = action.metavar == "FILE" and "one file" in action.help
                assert folder or file, f"wavetele {' '.join(path)} --out: {action.metavar} {action.help!r}"
    assert seen >= 12


def test_multicast_scouting_on_off_and_unset_over_a_config_file(tmp_path):
    from wavetele.kit.zenoh_session import zenoh_config

    conf_file = tmp_path / "z.json5"
    conf_file.write_text("{ scouting: { multicast: { enabled: true } } }", encoding="utf-8")

    def scouting(*argv: str) -> bool:
        conf = zenoh_config(_parse("record", *argv))
        return json.loads(conf.get_json("scouting/multicast/enabled"))

    assert scouting() is False  # off by default: nothing leaves the machine
    assert scouting("--multicast-scouting") is True
    assert scouting("--zenoh-config", str(conf_file)) is True  # the file decides when no flag says
    assert scouting("--zenoh-config", str(conf_file), "--no-multicast-scouting") is False
