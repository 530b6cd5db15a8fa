"""Foxglove export: schemas Foxglove's parser accepts, every exported message validates, times and sequence kept.

The rules are those of ``parseJsonSchema`` in ``packages/mcap-support/src/parseJsonSchema.ts`` of
``foxglove/studio`` and ``lichtblick-suite/lichtblick`` (``wavetele.analysis.foxglove_rules``); the
files are read with the official ``mcap`` reader.
"""

from __future__ import annotations

import json
import math
import subprocess

import jsonschema
import numpy as np
import pytest
from mcap.reader import make_reader
from recording.conftest import SAMPLE, WAVETELE
from wavetele.common.packets import WavePacket

from wavetele.analysis.export import export_foxglove
from wavetele.analysis.foxglove import KIND_SCHEMAS, json_value, state_schema
from wavetele.analysis.foxglove_rules import JS_SAFE_INTEGER, foxglove_schema_errors
from wavetele.recording.reader import Recording

Validator = jsonschema.Draft202012Validator


@pytest.mark.parametrize("kind", sorted(KIND_SCHEMAS))
def test_static_schemas_are_valid_json_schema(kind):
    Validator.check_schema(KIND_SCHEMAS[kind])


@pytest.mark.parametrize("kind", sorted(KIND_SCHEMAS))
def test_static_schemas_pass_foxglove_rules(kind):
    assert foxglove_schema_errors(KIND_SCHEMAS[kind]) == []


_OBJ = {"type": "object"}


@pytest.mark.parametrize(
    ("schema", "fragment"),
    [
        ({"type": "object", "properties": {"a": {"type": ["number", "null"]}}}, "unsupported type ['number', 'null']"),
        ({"type": "object", "properties": {"a": {"type": ["string", "integer"]}}}, "unsupported type ['string', 'integer']"),
        ({"type": "object", "properties": {"a": {"type": "null"}}}, "unsupported type 'null'"),
        ({"type": "object", "properties": {"a": {"description": "no type"}}}, "unsupported type None"),
        (_OBJ, "needs a 'properties' map"),
        ({"type": "object", "properties": {"a": _OBJ}}, "(root).a: an object schema needs a 'properties' map"),
        ({"properties": {}}, 'expected "type": "object"'),
        ({"type": "object", "properties": {"a": {"type": "array"}}}, "an array needs one 'items' schema"),
        (
            {"type": "object", "properties": {"a": {"type": "array", "items": {"type": "array", "items": {"type": "number"}}}}},
            "no arrays of arrays",
        ),
        ({"type": "object", "properties": {"a": {"type": "array", "items": [{"type": "number"}]}}}, "one 'items' schema"),
        ({"type": "object", "properties": {"a": {"oneOf": [{"const": "x"}, {"const": 1}]}}}, "number consts"),
        ({"type": "object", "properties": {"a": {"type": "string", "contentEncoding": "base32"}}}, "contentEncoding 'base32'"),
        (
            {
                "type": "object",
                "properties": {"a": {"type": "array", "items": {"type": "object", "properties": {"b": {"type": ["x"]}}}}},
            },
            "(root).a[].b",
        ),
    ],
)
def test_foxglove_rules_reject_what_the_parser_throws_on(schema, fragment):
    errors = foxglove_schema_errors(schema)
    assert errors and any(fragment in e for e in errors), errors


def test_foxglove_rules_accept_what_the_parser_types():
    ok = {
        "type": "object",
        "properties": {
            "flag": {"type": "boolean"},
            "blob": {"type": "string", "contentEncoding": "base64"},
            "n": {"type": "integer"},
            "v": {"type": "array", "items": {"type": "number"}},
            "level": {"oneOf": [{"title": "A", "const": 0}, {"title": "B", "const": 1}]},
            "nested": {
                "type": "object",
                "properties": {"rows": {"type": "array", "items": {"type": "object", "properties": {}}}},
            },
        },
    }
    assert foxglove_schema_errors(ok) == []


def test_state_schema_groups_vector_fields_into_arrays():
    schema = state_schema({"tick": 1, "t_ns": 2, "x.0": 0.1, "x.1": 0.2, "sigma": -1.0, "tau_hat": math.nan})
    Validator.check_schema(schema)
    assert foxglove_schema_errors(schema) == []
    assert schema["properties"]["x"]["maxItems"] == 2 and schema["properties"]["t_s"]["type"] == "number"
    value = json_value(
        "state", {"tick": 1, "t_ns": 2, "x.0": 0.1, "x.1": 0.3, "v.0": 0.0, "v.1": math.nan, "sigma": -1.0, "tau_hat": math.nan}
    )
    assert value == {
        "tick": 1,
        "t_ns": 2,
        "t_s": 2e-9,
        "x": [0.1, 0.3],
        "sigma": -1.0,
    }  # NaN scalars and arrays holding one: absent
    Validator(schema).validate(value)


def test_wave_packet_json_uses_field_names_and_arrays():
    p = WavePacket("s", 1, 7, 3, 4, 99, np.array([0.5, -0.5]), np.array([1.0, 2.0]), 0.1, 0.2, 0.3, 2)
    value = json_value("wave", p)
    assert value["w"] == [0.5, -0.5] and value["send_ns"] == 99 and value["incarnation"] == 7
    Validator(KIND_SCHEMAS["wave"]).validate(value)


@pytest.fixture(scope="module")
def exported(synth_file, tmp_path_factory):
    out = tmp_path_factory.mktemp("fox") / "fox.mcap"
    result = export_foxglove(synth_file, out)
    return out, result


def _big_integers_have_seconds(value: object, where: str = "") -> list[str]:
    """Where an integer beyond 2^53 (which JavaScript cannot hold) lacks its float-seconds companion."""
    bad = []
    if isinstance(value, dict):
        for k, v in value.items():
            if isinstance(v, int) and not isinstance(v, bool) and abs(v) > JS_SAFE_INTEGER:
                companion = value.get(k[: -len("_ns")] + "_s") if k.endswith("_ns") else None
                if not (isinstance(companion, float) and companion == pytest.approx(v / 1e9, abs=1e-6)):
                    bad.append(f"{where}.{k}")
            bad += _big_integers_have_seconds(v, f"{where}.{k}")
    elif isinstance(value, list):
        for i, v in enumerate(value):
            bad += _big_integers_have_seconds(v, f"{where}[{i}]")
    return bad


def _check_export_file(out):
    """Read an export with the official mcap reader: every schema passes Foxglove's rules, every message validates."""
    with out.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        validators = {}
        for sid, schema in summary.schemas.items():
            assert schema.encoding == "jsonschema"
            doc = json.loads(schema.data)
            Validator.check_schema(doc)
            assert foxglove_schema_errors(doc, schema.name) == []
            validators[sid] = Validator(doc)
        n, logs = 0, 0
        for schema, channel, message in reader.iter_messages():
            assert channel.message_encoding == "json"
            value = json.loads(message.data)
            validators[schema.id].validate(value)
            assert _big_integers_have_seconds(value) == [], (channel.topic, value)
            logs += schema.name == "foxglove.Log"
            n += 1
    return n, logs


def test_every_exported_message_validates_against_its_channel_schema(exported, synth_file):
    out, result = exported
    n, logs = _check_export_file(out)
    src = Recording(synth_file)
    alive = sum(c.count for c in src.channels.values() if c.kind == "alive")
    assert logs == alive  # each liveliness change is also a foxglove.Log line (the sample test has some)
    assert n == src.message_count + alive == sum(result.written.values())
    assert all(t.startswith("/wavetele/synth/") for t in result.written)
    assert not result.skipped


def test_the_shipped_real_recording_exports_to_schemas_foxglove_accepts(tmp_path):
    # the sample comes from real processes (NaN percentiles, null truth times, nested netem maps)
    out = tmp_path / "sample-foxglove.mcap"
    result = export_foxglove(SAMPLE, out)
    n, logs = _check_export_file(out)
    assert n == sum(result.written.values()) > 0
    assert logs == sum(c.count for c in Recording(SAMPLE).channels.values() if c.kind == "alive") > 0
    truth = Recording(out).maps("/wavetele/sample/netem/truth")
    lost = [t for t in truth if t["fate"] != "delivered"]
    assert lost and all("applied_delay_s" not in t and "release_ns" not in t for t in lost)


def test_export_keeps_times_sequence_metadata_and_attachments(exported, synth_file):
    out, _ = exported
    src, dst = Recording(synth_file), Recording(out)
    a = [(m.log_ns, m.publish_ns, m.sequence) for m in src.raw("state/slave")]
    b = [(m.log_ns, m.publish_ns, m.sequence) for m in dst.raw("/wavetele/synth/state/slave")]
    assert a == b
    assert dst.metadata == src.metadata and dst.attachments == src.attachments
    truth = next(m.value for m in dst.messages("/wavetele/synth/netem/truth") if m.value["fate"] == "delivered")
    assert truth["applied_delay_s"] == pytest.approx((truth["release_ns"] - truth["arrival_ns"]) / 1e9)
    x = dst.array("/wavetele/synth/state/slave", "x")
    assert np.allclose(x, src.array("state/slave", "x"))


def test_export_cli_needs_a_format(synth_file, tmp_path):
    res = subprocess.run(
        [*WAVETELE, "export", str(synth_file), "-o", str(tmp_path / "x.mcap")], capture_output=True, text=True, timeout=60
    )
    assert res.returncode == 2 and "--foxglove" in res.stderr
    res = subprocess.run(
        [*WAVETELE, "export", str(synth_file), "--foxglove", "--quiet", "--keys", "state/*", "-o", str(tmp_path / "x.mcap")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert res.returncode == 0, res.stderr
    assert {c.key for c in Recording(tmp_path / "x.mcap").channels.values()} == {"state/master", "state/slave"}
