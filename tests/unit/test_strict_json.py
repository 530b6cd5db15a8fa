"""The JSON files runs and processes leave are strict: what an empty histogram reports as NaN is null there."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from wavetele.common.histogram import Histogram

from wavetele.kit.strict_json import dumps, json_safe
from wavetele.stack.run import _netem_timing, timing


def _strict(text: str):
    """Parse as a strict reader does (a browser's JSON.parse, jq): NaN and Infinity are not JSON."""

    def refuse(name: str):
        raise ValueError(f"not JSON: {name}")

    return json.loads(text, parse_constant=refuse)


def test_non_finite_values_become_null_at_any_depth_and_numpy_scalars_plain_numbers():
    obj = {"a": math.nan, "b": [1.0, math.inf, (-math.inf, 2)], "c": {"d": np.float64(0.5), "e": np.int64(3)}}
    assert json_safe(obj) == {"a": None, "b": [1.0, None, [None, 2]], "c": {"d": 0.5, "e": 3}}
    assert type(json_safe(np.int64(3))) is int
    assert _strict(dumps(obj)) == {"a": None, "b": [1.0, None, [None, 2]], "c": {"d": 0.5, "e": 3}}
    assert dumps(obj).endswith("\n")


def test_an_empty_histograms_summary_is_written_as_nulls():
    summary = Histogram().summary(1e-3)
    assert all(math.isnan(v) for v in summary.values())  # what a netem that released nothing reports
    assert set(_strict(dumps(summary)).values()) == {None}


def test_what_is_left_unwritable_is_refused_not_written():
    with pytest.raises(TypeError):
        dumps({"array": np.zeros(2)})  # not a scalar: the caller converts it, nothing is silently lost


def test_a_run_shorter_than_its_delay_has_no_netem_percentiles_and_says_so():
    loop = {"lateness_us_p50": 30.0, "lateness_us_p99": 200.0, "lateness_us_p999": 900.0, "late_share": 0.01}
    empty = {"p50": None, "p99": None, "p999": None, "max": None}  # as strict JSON brings an empty histogram back
    summaries = {
        "probe": {"loop": loop | {"missed_share": 0.0, "body_us_p50": 2.0}},
        "master": {"loop": loop | {"missed_share": 0.0, "body_us_p50": 60.0}},
        "slave": {"loop": loop | {"lateness_us_p99": None, "missed_share": 0.0, "body_us_p50": 70.0}},
        "netem": {
            "wake_lateness_us": empty,
            "directions": {"forward": {"lateness_us": empty}, "backward": {"lateness_us": empty}},
        },
    }
    t = timing(summaries)
    assert t["netem"] == {"release_lateness_us_p99": None, "wake_lateness_us_p99": None, "p99_vs_probe": None}
    assert t["master"]["p99_vs_probe"] == 1.0 and t["slave"]["p99_vs_probe"] is None
    assert _netem_timing(t["netem"]) == "; netem released nothing"
