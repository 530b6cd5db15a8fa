"""The shipped Foxglove layout: it is the one the export writes for the sample, and every path it plots exists.

Paths follow Foxglove's message path syntax (``packages/message-path/src/grammar.ne`` in
``lichtblick-suite/lichtblick``): ``/topic{field=="value"}.a.b[0]``. Each is resolved against the
exported channel's schema and must find a number in at least one message.
"""

from __future__ import annotations

import json
import re
import subprocess
from pathlib import Path

import pytest
from recording.conftest import SAMPLE, WAVETELE

from wavetele.analysis.export import export_foxglove, layout_for
from wavetele.analysis.foxglove_layout import layout
from wavetele.recording.reader import Recording

DOC = Path(__file__).resolve().parents[2] / "docs" / "foxglove" / "wavetele.json"
_PATH = re.compile(
    r"^(?P<topic>/[A-Za-z0-9_/-]+)(?:\{(?P<fk>[A-Za-z0-9_]+)==\"(?P<fv>[^\"]*)\"\})?(?P<fields>(?:\.[A-Za-z0-9_-]+(?:\[\d+\])?)+)$"
)


@pytest.fixture(scope="module")
def sample_export(tmp_path_factory):
    out = tmp_path_factory.mktemp("foxlayout") / "sample-foxglove.mcap"
    return out, export_foxglove(SAMPLE, out)


def _resolve(schema: dict, fields: str) -> list[tuple[str, int | None]]:
    """``.a.b[0]`` → [("a", None), ("b", 0)], checked against the schema's declared properties."""
    steps = []
    node = schema
    for name, index in re.findall(r"\.([A-Za-z0-9_-]+)(?:\[(\d+)\])?", fields):
        prop = node["properties"].get(name)
        assert prop is not None, f"{name} is not declared (declared: {sorted(node['properties'])})"
        if index:
            assert prop["type"] == "array" and int(index) < prop.get("maxItems", 1 << 30)
            prop = prop["items"]
        steps.append((name, int(index) if index else None))
        node = prop
    assert node["type"] in ("number", "integer"), f"{fields} is not a number"
    return steps


def _value(msg: dict, steps: list[tuple[str, int | None]]) -> object:
    for name, index in steps:
        if not isinstance(msg, dict) or name not in msg:
            return None
        msg = msg[name] if index is None else msg[name][index]
    return msg


def test_shipped_layout_is_the_one_the_export_writes_for_the_sample(sample_export):
    _, result = sample_export
    shipped = json.loads(DOC.read_text(encoding="utf-8"))
    assert shipped == layout_for(result), (
        "regenerate: wavetele export recordings/sample.mcap --foxglove --layout docs/foxglove/wavetele.json"
    )


def test_every_plotted_path_exists_and_has_data(sample_export):
    out, result = sample_export
    rec = Recording(out)
    config = layout_for(result)["configById"]
    paths = [p["value"] for c in config.values() for p in c.get("paths", [])]
    assert len(paths) >= 20
    for path in paths:
        m = _PATH.match(path)
        assert m, f"not a message path: {path}"
        topic = m["topic"]
        assert topic in result.schemas, f"{path}: no channel {topic}"
        steps = _resolve(result.schemas[topic], m["fields"])
        msgs = [d for d in rec.maps(topic) if m["fk"] is None or d.get(m["fk"]) == m["fv"]]
        assert any(isinstance(_value(d, steps), int | float) for d in msgs), f"{path}: no message has a number there"
    log_topic = config["RosOut!log"]["topicToRender"]
    assert result.schemas[log_topic]["title"] == "foxglove.Log" and result.written[log_topic] > 0


def test_layout_expands_vectors_and_drops_fields_a_run_lacks():
    state = {
        "master": {"x": {"type": "array", "items": {"type": "number"}, "maxItems": 2}, "ref": {"type": "number"}},
        "slave": {},
    }
    plots = layout("s2", state)["configById"]["Plot!positions"]["paths"]
    assert [p["value"] for p in plots] == [
        "/wavetele/s2/state/master.ref",
        "/wavetele/s2/state/master.x[0]",
        "/wavetele/s2/state/master.x[1]",
    ]


def test_export_cli_writes_the_layout(tmp_path):
    res = subprocess.run(
        [
            *WAVETELE,
            "export",
            str(SAMPLE),
            "--foxglove",
            "--quiet",
            "-o",
            str(tmp_path / "x.mcap"),
            "--layout",
            str(tmp_path / "l.json"),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert res.returncode == 0, res.stderr
    assert json.loads((tmp_path / "l.json").read_text(encoding="utf-8")) == json.loads(DOC.read_text(encoding="utf-8"))
