"""The recorder's key filter on its own: which subscription stores a key, what excludes and explicit includes do."""

from __future__ import annotations

import pytest
from wavetele.common.config import ConfigError

from wavetele.recording.key_filter import NOT_STORED, KeyFilter, session_key_expr

B = "wavetele/s"


def test_the_first_subscription_that_covers_a_key_stores_it_and_excludes_win():
    kf = KeyFilter([f"{B}/state/*", f"{B}/*/master", f"{B}/netem/**"], [f"{B}/netem/state"])
    assert kf.owner(f"{B}/state/master") == 0  # also covered by */master: stored through the first only
    assert kf.owner(f"{B}/meta/master") == 1
    assert kf.owner(f"{B}/netem/truth") == 2
    assert kf.owner(f"{B}/netem/state") == NOT_STORED
    assert kf.owner(f"{B}/m2s/sent") == NOT_STORED
    assert kf.owner("wavetele/other/state/master") == NOT_STORED
    assert kf.owner(f"{B}/state/master") == 0  # cached answer, same as the first


def test_alive_is_kept_unless_excluded_or_left_out_by_explicit_includes():
    default = KeyFilter([f"{B}/state/*"], [f"{B}/alive/netem"])
    assert default.keeps_alive(f"{B}/alive/master") and not default.keeps_alive(f"{B}/alive/netem")
    explicit = KeyFilter([f"{B}/state/*", f"{B}/alive/slave"], explicit=True)
    assert explicit.keeps_alive(f"{B}/alive/slave") and not explicit.keeps_alive(f"{B}/alive/master")


def test_covers_asks_for_every_key_of_the_expression():
    kf = KeyFilter([f"{B}/**"])
    assert kf.covers(f"{B}/meta/*")
    assert not KeyFilter([f"{B}/meta/master"]).covers(f"{B}/meta/*")


def test_key_expressions_are_read_below_the_session_unless_whole():
    assert session_key_expr("state/*", "s", "--include") == f"{B}/state/*"
    assert session_key_expr(" wavetele/t/meta/** ", "s", "--include") == "wavetele/t/meta/**"


@pytest.mark.parametrize("bad", ["state//x", "state/", "/state"])
def test_a_malformed_key_expression_names_the_flag_and_the_value(bad):
    with pytest.raises(ConfigError, match="not a Zenoh key expression") as err:
        session_key_expr(bad, "s", "--exclude")
    assert err.value.source == "--exclude" and err.value.where == bad
