"""Foxglove export: valid JSON Schemas, every exported message validates, times and sequence kept."""

from __future__ import annotations

import json
import math
import subprocess

import jsonschema
import numpy as np
import pytest
from mcap.reader import make_reader
from recording.conftest import WAVETELE
from wavetele.common.packets import WavePacket

from wavetele.analysis.export import export_foxglove
from wavetele.analysis.foxglove import KIND_SCHEMAS, json_value, state_schema
from wavetele.recording.reader import Recording

Validator = jsonschema.Draft202012Validator


@pytest.mark.parametrize("kind", sorted(KIND_SCHEMAS))
def test_static_schemas_are_valid_json_schema(kind):
    Validator.check_schema(KIND_SCHEMAS[kind])


def test_state_schema_groups_vector_fields_into_arrays():
    schema = state_schema({"tick": 1, "t_ns": 2, "x.0": 0.1, "x.1": 0.2, "sigma": -1.0})
    Validator.check_schema(schema)
    assert schema["properties"]["x"]["maxItems"] == 2
    value = json_value("state", {"tick": 1, "t_ns": 2, "x.0": 0.1, "x.1": math.nan, "sigma": -1.0})
    assert value == {"tick": 1, "t_ns": 2, "x": [0.1, None], "sigma": -1.0}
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


def test_every_exported_message_validates_against_its_channel_schema(exported, synth_file):
    out, result = exported
    with out.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        validators = {}
        for sid, schema in summary.schemas.items():
            assert schema.encoding == "jsonschema"
            doc = json.loads(schema.data)
            Validator.check_schema(doc)
            validators[sid] = Validator(doc)
        n = 0
        for schema, channel, message in reader.iter_messages():
            assert channel.message_encoding == "json" and channel.topic.startswith("/wavetele/synth/")
            validators[schema.id].validate(json.loads(message.data))
            n += 1
    assert n == Recording(synth_file).message_count == sum(result.written.values())
    assert not result.skipped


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
