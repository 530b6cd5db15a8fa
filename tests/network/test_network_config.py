"""Network config: loading from TOML tables, clear errors, histogram files, hash, README examples."""

from __future__ import annotations

import re
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
from wavetele.common.config import ConfigError, load, reference_rows, replace_path
from wavetele.common.delay_profiles import Fluctuation
from wavetele.common.network import (
    Blackouts,
    FourStateLoss,
    GilbertElliottLoss,
    HistogramJitter,
    LinkConfig,
    NetworkConfig,
    ParetoNormalJitter,
    load_histogram,
)

README = Path(__file__).resolve().parents[2] / "docs" / "netem-model.md"


def _load(data: dict) -> NetworkConfig:
    return load(NetworkConfig, data, source="scenario.toml", prefix="network")


def test_full_table_loads():
    cfg = _load(
        {
            "seed": 7,
            "forward": {
                "delay": {"kind": "fluctuation", "low_s": 5.0, "high_s": 6.0},
                "jitter": {"kind": "paretonormal", "jitter_s": 0.002, "correlation": 0.25},
                "loss": {"kind": "gilbert-elliott", "p": 0.01, "r": 0.5, "loss_in_bad": 0.9},
                "blackouts": {"policy": "hold", "windows": [[10, 11]], "period_s": 30, "duration_s": 0.5},
                "duplicate": 0.01,
                "ordering": "free",
                "rate_bps": 1e6,
            },
        }
    )
    fwd = cfg.forward
    assert cfg.seed == 7 and isinstance(fwd.delay, Fluctuation)
    assert fwd.jitter == ParetoNormalJitter(jitter_s=0.002, correlation=0.25)
    assert fwd.loss == GilbertElliottLoss(p=0.01, r=0.5, loss_in_bad=0.9)
    assert fwd.blackouts == Blackouts(policy="hold", windows=((10.0, 11.0),), period_s=30.0, duration_s=0.5)
    assert cfg.backward == LinkConfig()


@pytest.mark.parametrize(
    ("data", "where", "says"),
    [
        ({"forward": {"loss": {"kind": "bernoulli", "p": 1.5}}}, "network.forward.loss.p", "out of range"),
        ({"forward": {"jiter": {}}}, "network.forward.jiter", "unknown key"),
        ({"forward": {"jitter": {"kind": "gauss"}}}, "network.forward.jitter.kind", "'uniform'"),
        ({"forward": {"jitter": {"kind": "normal", "correlation": 1.0}}}, "network.forward.jitter.correlation", "< 1.0"),
        ({"backward": {"ordering": "lifo"}}, "network.backward.ordering", "'fifo'"),
        ({"backward": {"queue_packets": 10.5}}, "network.backward.queue_packets", "integer"),
        ({"seed": -1}, "network.seed", "out of range"),
        ({"forward": {"blackouts": {"period_s": 1.0, "duration_s": 1.0}}}, "network.forward.blackouts", "below period_s"),
        ({"forward": {"blackouts": {"duration_s": 1.0}}}, "network.forward.blackouts", "go together"),
        ({"forward": {"blackouts": {"windows": [[2, 1]]}}}, "network.forward.blackouts", "start_s < end_s"),
        ({"forward": {"loss": {"kind": "4-state", "p13": 0.6, "p14": 0.6}}}, "network.forward.loss", "exceeds 1"),
        ({"forward": {"loss": {"kind": "4-state", "p13": 0.1, "p31": 0.0}}}, "network.forward.loss", "never end"),
        ({"forward": {"loss": {"kind": "gilbert-elliott", "r": 0.0}}}, "network.forward.loss.r", "out of range"),
    ],
)
def test_bad_values_name_their_key(data, where, says):
    with pytest.raises(ConfigError) as info:
        _load(data)
    assert info.value.where == where
    assert says in str(info.value) and "scenario.toml" in str(info.value)


def _write(tmp_path, text: str) -> Path:
    path = tmp_path / "law.csv"
    path.write_text(text, encoding="utf-8")
    return path


@pytest.mark.parametrize(
    ("text", "line", "says"),
    [
        ("0.001,1\n0.002,x\n", 2, "weight"),
        ("# header comment\nvalue_s,weight\n0.001,1\n0.002,2,3\n", 4, "one value"),
        ("0.001\nfast\n", 2, "value"),
        ("0.001,1\n0.002,-1\n", 2, "negative"),
        ("0.001\ninf\n", 2, "finite"),
    ],
)
def test_bad_histogram_line_names_file_and_line(tmp_path, text, line, says):
    path = _write(tmp_path, text)
    with pytest.raises(ConfigError) as info:
        _load({"forward": {"jitter": {"kind": "histogram", "path": str(path)}}})
    assert info.value.source == str(path) and info.value.where == f"line {line}"
    assert says in str(info.value)


def test_histogram_file_problems(tmp_path):
    with pytest.raises(ConfigError, match="not found"):
        load_histogram(tmp_path / "missing.csv")
    with pytest.raises(ConfigError, match="no value with a positive weight"):
        load_histogram(_write(tmp_path, "0.001,0\n"))
    with pytest.raises(ConfigError, match="cannot be scaled"):
        _load({"forward": {"jitter": {"kind": "histogram", "path": str(_write(tmp_path, "0.003\n0.003\n")), "jitter_s": 0.001}}})
    with pytest.raises(ConfigError, match="path must name"):
        _load({"forward": {"jitter": {"kind": "histogram"}}})


def test_histogram_formats(tmp_path):
    table = load_histogram(_write(tmp_path, "value_s;weight\n2 1\n1\t3\n2,1  # again\n"), scale=0.5)
    assert table.values == (0.5, 1.0) and table.cumulative == (0.6, 1.0)
    assert HistogramJitter(path=str(tmp_path / "law.csv")).table.values == (1.0, 2.0)


def test_config_hash_is_stable_and_sensitive():
    a = NetworkConfig(seed=1)
    assert a.config_hash() == NetworkConfig(seed=1).config_hash()
    assert len(a.config_hash()) == 16 and int(a.config_hash(), 16) >= 0
    assert a.config_hash() != NetworkConfig(seed=2).config_hash()
    b = replace_path(a, "forward.loss", {"kind": "4-state", "p13": 0.01, "p31": 0.5})
    assert b.forward.loss == FourStateLoss(p13=0.01, p31=0.5)
    assert b.config_hash() != a.config_hash()


def test_every_option_is_documented():
    rows = reference_rows(LinkConfig)
    keys = {r[0] for r in rows}
    assert {"jitter(kind=paretonormal).jitter_s", "loss(kind=4-state).p14", "blackouts.policy", "queue_s"} <= keys
    assert all(r[4] for r in rows if r[0] != "kind" and not r[0].endswith(".kind")), [r[0] for r in rows if not r[4]]


def _readme_examples() -> list[tuple[str, dict]]:
    text = README.read_text(encoding="utf-8")
    blocks = re.findall(r"```toml\n(.*?)```", text, flags=re.S)
    return [(b.splitlines()[0], tomllib.loads(b)) for b in blocks]


@pytest.mark.parametrize(("title", "data"), _readme_examples())
def test_readme_examples_load(title, data):
    cfg = load(NetworkConfig, data["network"], source=f"README example {title}", prefix="network")
    assert isinstance(cfg, NetworkConfig)


def test_readme_documents_every_option():
    text = README.read_text(encoding="utf-8")
    for key, *_ in reference_rows(LinkConfig):
        assert f"`{key}`" in text, key


def test_importing_the_model_pulls_in_no_transport():
    code = "import sys, wavetele.common.network; print(sorted(m for m in ('zenoh', 'mcap', 'scipy') if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=README.parents[2])
    assert out.stdout.strip() == "[]"
