"""The sample → MCAP message mapping: kinds, encodings, publish time and sequence, the topic-keyed sink."""

from __future__ import annotations

import msgpack
import pytest
from mcap.reader import make_reader
from wavetele.common.batch import pack_batch
from wavetele.common.packets import WavePacket, encode

from wavetele.recording.layout import McapSink, kind_of, msgpack_spec, stamp, suffix_of

RECV = 5_000


@pytest.mark.parametrize(
    ("key", "kind"),
    [
        ("wavetele/s/m2s/sent", "wave"),
        ("wavetele/s/s2m/recv", "wave"),
        ("wavetele/s/state/slave", "state"),
        ("wavetele/s/netem/truth", "truth"),
        ("wavetele/s/netem/state", "netem-state"),
        ("wavetele/s/meta/master", "meta"),
        ("wavetele/s/alive/netem", "alive"),
        ("wavetele/s/clock/master", "other"),
        ("elsewhere/x", "other"),
    ],
)
def test_kind_of_each_key(key, kind):
    assert kind_of(key) == kind


def test_suffix_is_the_part_below_the_session():
    assert suffix_of("wavetele/run1/state/slave") == "state/slave"
    assert suffix_of("other/a/b") == "other/a/b"


def test_wave_packet_stamp_is_its_send_time_and_seq_mod_2_32():
    data = encode(WavePacket("s", 0, 1, 2**32 + 7, 3, 123_456, 0.0, 0.0))
    assert stamp("wave", data, RECV) == (123_456, 7)


@pytest.mark.parametrize("kind", ["state", "truth"])
def test_batches_are_stamped_with_the_receive_time_without_being_unpacked(kind):
    batch = pack_batch(3, 30, ("t_ns", "seq"), [[999, 42]])
    assert stamp(kind, batch, RECV) == (RECV, 0)
    assert stamp(kind, b"\xc1 not even msgpack", RECV) == (RECV, 0)  # nothing is parsed


@pytest.mark.parametrize(
    "payload", [b"\xc1not msgpack", msgpack.packb([1, 2]), msgpack.packb({"t_ns": -5}), msgpack.packb({"t": True})]
)
def test_stamp_falls_back_to_receive_time(payload):
    assert stamp("wave", payload, RECV) == (RECV, 0)


def test_foreign_payloads_get_the_encoding_they_parse_as():
    assert msgpack_spec("x/y", msgpack.packb({"a": 1})).encoding == "msgpack"
    assert msgpack_spec("x/y", b'{"a": 1}').encoding == "json"
    assert msgpack_spec("x/y", b"\xff\xfe\x00").encoding == "application/octet-stream"
    alive = msgpack_spec("wavetele/s/alive/master", b"")
    assert (alive.encoding, alive.schema_name) == ("json", "wavetele.Alive")


def test_sink_registers_a_channel_per_topic_on_first_sight_and_keeps_bytes(tmp_path):
    sink = McapSink.create(tmp_path / "t.mcap")
    payloads = [msgpack.packb({"i": i}) for i in range(5)]
    for i, p in enumerate(payloads):
        sink.write("wavetele/s/a" if i % 2 else "wavetele/s/b", i, p, publish_ns=100 + i, sequence=i)
    sink.write("wavetele/s/alive/x", 9, b'{"alive":true}')
    assert sink.counts == {"wavetele/s/b": 3, "wavetele/s/a": 2, "wavetele/s/alive/x": 1}
    sink.finish()
    with (tmp_path / "t.mcap").open("rb") as f:
        reader = make_reader(f)
        got = [(c.topic, m.log_time, m.publish_time, m.sequence, m.data) for _, c, m in reader.iter_messages()]
        summary = reader.get_summary()
    assert [g[4] for g in got[:5]] == payloads
    assert got[1][:4] == ("wavetele/s/a", 1, 101, 1)
    assert {c.topic: c.message_encoding for c in summary.channels.values()}["wavetele/s/alive/x"] == "json"
    assert [s.name for s in summary.schemas.values()] == ["wavetele.Alive"]
