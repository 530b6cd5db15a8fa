"""netem's one-line impairments in tc-netem's words: each gives the NetworkConfig of the equivalent TOML.

The TOML side goes through ``--config`` (the loader every network file uses), the one-liner through
the same command line, so both arrive by the path a user takes; bad words fail with the clause
and the word named.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import pytest
from e2e.procs import run_command
from wavetele.common.config import ConfigError
from wavetele.common.network import NetworkConfig
from wavetele.netem.proxy import proxy_config
from wavetele.netem.proxy_args import register

from wavetele.stack import run_args
from wavetele.stack.run import impaired

ROOT = Path(__file__).resolve().parents[2]


def parse(*argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    register(parser.add_subparsers())
    return parser.parse_args(["netem", *argv])


def from_toml(tmp_path: Path, link: str, *, directions: tuple[str, ...] = ("forward", "backward")) -> NetworkConfig:
    """The network of a TOML file with ``link`` (dotted-key lines of a link table) in each of ``directions``."""
    text = "".join(f"[{d}]\n{link}\n" for d in directions)
    path = tmp_path / "net.toml"
    path.write_text(text, encoding="utf-8")
    return proxy_config(parse("--config", str(path))).network


CASES = [
    (["--delay", "50ms"], 'delay = {kind = "constant", value_s = 0.05}'),
    (
        ["--delay", "50ms", "5ms", "25%"],
        'delay = {kind = "constant", value_s = 0.05}\njitter = {kind = "uniform", jitter_s = 0.005, correlation = 0.25}',
    ),
    (
        ["--delay", "100ms", "20ms", "distribution", "normal"],
        'delay = {kind = "constant", value_s = 0.1}\njitter = {kind = "normal", jitter_s = 0.02}',
    ),
    (
        ["--delay", "1.5s", "300us", "10%", "distribution", "paretonormal"],  # µs and us alike
        'delay = {kind = "constant", value_s = 1.5}\njitter = {kind = "paretonormal", jitter_s = 0.0003, correlation = 0.1}',
    ),
    (
        ["--delay", "1.1ms", "700µs"],
        'delay = {kind = "constant", value_s = 0.0011}\njitter = {kind = "uniform", jitter_s = 0.0007}',
    ),
    (["--loss", "1%"], 'loss = {kind = "bernoulli", p = 0.01}'),
    (["--loss", "random", "0.5%"], 'loss = {kind = "bernoulli", p = 0.005}'),
    (["--loss", "gemodel", "1%"], 'loss = {kind = "gilbert-elliott", p = 0.01, r = 0.99, loss_in_bad = 1.0, loss_in_good = 0.0}'),
    (
        ["--loss", "gemodel", "1%", "10%", "70%", "0.1%"],
        'loss = {kind = "gilbert-elliott", p = 0.01, r = 0.1, loss_in_bad = 0.7, loss_in_good = 0.001}',
    ),
    (["--loss", "state", "1%"], 'loss = {kind = "4-state", p13 = 0.01, p31 = 0.99, p32 = 0.0, p23 = 1.0, p14 = 0.0}'),
    (
        ["--loss", "state", "1%", "30%", "5%", "40%", "2%"],
        'loss = {kind = "4-state", p13 = 0.01, p31 = 0.3, p32 = 0.05, p23 = 0.4, p14 = 0.02}',
    ),
    (["--duplicate", "1%"], "duplicate = 0.01"),
    (["--rate", "1mbit"], "rate_bps = 1000000.0"),
    (["--rate", "100kbps", "28"], "rate_bps = 800000.0\noverhead_bytes = 28"),
    (["--rate", "2Mibit"], "rate_bps = 2097152.0"),
    (["--limit", "5000"], "queue_packets = 5000"),
    (["--ordering", "free"], 'ordering = "free"'),
    (
        ["--delay", "50ms", "5ms", "--loss", "1%", "--duplicate", "1%", "--rate", "1mbit", "--ordering", "free"],
        'delay = {kind = "constant", value_s = 0.05}\njitter = {kind = "uniform", jitter_s = 0.005}\n'
        'loss = {kind = "bernoulli", p = 0.01}\nduplicate = 0.01\nrate_bps = 1000000.0\nordering = "free"',
    ),
]


@pytest.mark.parametrize(("argv", "toml"), CASES, ids=[" ".join(a) for a, _ in CASES])
def test_each_one_liner_is_the_network_of_the_equivalent_toml(tmp_path, argv, toml):
    got = proxy_config(parse(*argv)).network
    assert got == from_toml(tmp_path, toml)
    assert got != NetworkConfig()


def test_direction_changes_one_side_only(tmp_path):
    got = proxy_config(parse("--loss", "5%", "--direction", "backward")).network
    assert got == from_toml(tmp_path, 'loss = {kind = "bernoulli", p = 0.05}', directions=("backward",))
    assert got.forward == NetworkConfig().forward


def test_on_top_of_a_config_only_the_named_fields_change_and_delay_alone_removes_the_jitter(tmp_path):
    base = tmp_path / "base.toml"
    base.write_text(
        'seed = 9\n[forward]\ndelay = {kind = "sine", mean_s = 0.2, amplitude_s = 0.1, period_s = 4.0}\n'
        'jitter = {kind = "normal", jitter_s = 0.01}\nloss = {kind = "bernoulli", p = 0.2}\nrate_bps = 5e5\n',
        encoding="utf-8",
    )
    before = proxy_config(parse("--config", str(base))).network
    after = proxy_config(parse("--config", str(base), "--delay", "30ms", "--direction", "forward")).network
    assert after.forward.delay.value_s == 0.03 and after.forward.jitter is None  # tc: a delay clause owns its jitter
    assert (after.seed, after.forward.loss, after.forward.rate_bps) == (9, before.forward.loss, 5e5)
    assert after.backward == before.backward


BAD = [
    (["--delay", "50"], "a time needs its unit"),
    (["--delay", "50", "ms"], "a time needs its unit"),
    (["--delay", "50mins"], "unknown time unit 'mins'"),
    (["--delay", "fast"], "expected a time such as 50ms"),
    (["--delay", "50ms", "5ms", "100%"], "jitter.correlation"),  # the model's own bound, as for the TOML
    (["--delay", "50ms", "distribution", "normal"], "needs a JITTER"),
    (["--delay", "50ms", "5ms", "distribution", "laplace"], "'laplace' is not one of"),
    (["--delay", "50ms", "5ms", "25%", "1%"], "unexpected '1%'"),
    (["--loss", "1"], "write 1%"),
    (["--loss", "150%"], "between 0% and 100%"),
    (["--loss", "1%", "25%"], "no correlation for random loss"),
    (["--loss", "gemodel"], "expected loss [random] P%"),
    (["--loss", "1%", "ecn"], "nothing to mark"),
    (["--loss", "state", "10%", "0%"], "burst period would never end"),  # the model's cross-field check
    (["--duplicate", "1%", "50%"], "no correlation for duplication"),
    (["--rate", "1000"], "a rate needs its unit"),
    (["--rate", "1mbyte"], "unknown rate unit 'mbyte'"),
    (["--rate", "1mbit", "20", "53"], "CELLSIZE"),
    (["--rate", "1mbit", "-4"], "overhead_bytes"),
    (["--limit", "lots"], "expected a number of packets"),
    (["--reorder", "25%", "50%"], "refused: tc's reorder"),
    (["--corrupt", "1%"], "refused: the link model never changes"),
]


@pytest.mark.parametrize(("argv", "message"), BAD, ids=[" ".join(a) for a, _ in BAD])
def test_bad_words_name_the_clause_and_say_why(argv, message):
    with pytest.raises(ConfigError) as err:
        proxy_config(parse(*argv))
    assert message in str(err.value)
    assert str(err.value).startswith(argv[0]), str(err.value)  # the clause as typed comes first


def test_one_liners_do_not_mix_with_the_client_flags(tmp_path):
    from wavetele.netem.proxy import run_cli

    with pytest.raises(ConfigError, match="--set JSON"):
        run_cli(parse("--get-config", "--loss", "1%", "--connect", "tcp/127.0.0.1:1"))


def _run_args(*argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    run_args.register(parser.add_subparsers())
    return parser.parse_args(["run", "paper-fig4", *argv])


def test_run_puts_them_in_the_scenario_netem_and_the_comparison_read(tmp_path):
    from wavetele.common.scenario import scenario_from_args, scenario_path

    sc = scenario_from_args(scenario_path("paper-fig4"))
    got = impaired(sc, _run_args("--delay", "50ms", "5ms", "--loss", "1%"))
    assert got.network.forward == got.network.backward
    assert (got.network.forward.delay.value_s, got.network.forward.jitter.jitter_s, got.network.forward.loss.p) == (
        0.05,
        0.005,
        0.01,
    )
    assert got.control == sc.control and got.network.seed == sc.network.seed
    assert impaired(sc, _run_args()) is sc
    with pytest.raises(ConfigError, match="leave out --no-netem"):
        impaired(sc, _run_args("--no-netem", "--loss", "1%"))


@pytest.mark.parametrize("command", ["netem", "run"])
def test_the_commands_exit_2_naming_the_word_and_write_nothing(tmp_path, command):
    out = tmp_path / "out"
    argv = {
        "netem": ["netem", "--delay", "50", "--session", "bad", "--connect", "tcp/127.0.0.1:1"],
        "run": ["run", "paper-fig4", "--delay", "50", "-o", str(out), "--quiet", "--session", "bad-tc"],
    }[command]
    r = run_command(
        [sys.executable, "-m", "wavetele.cli", *argv], timeout=60, cwd=ROOT
    )  # "run" starts processes when it goes wrong
    assert r.returncode == 2, r.stderr[-2000:]
    assert "--delay 50" in r.stderr and "a time needs its unit" in r.stderr
    assert "Traceback" not in r.stderr
    assert not out.exists()
