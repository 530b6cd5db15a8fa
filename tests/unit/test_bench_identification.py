"""``wavetele bench --only id``: the 1-joint-beside-7 rows run at the scenario's own identification settings."""

from __future__ import annotations

from wavetele.common.scenario import load_scenario

from wavetele.bench.command import bench_identification_dof


def test_dof_rows_use_the_scenario_settings_and_compare_within_the_run():
    cfg = load_scenario("paper-fig9").identification
    rows = bench_identification_dof(estimators=("correlation", "gcc-phat"), ticks=200, repeats=1)
    assert [(r["estimator"], r["dof"]) for r in rows] == [
        ("correlation", 1),
        ("correlation", 7),
        ("gcc-phat", 1),
        ("gcc-phat", 7),
    ]
    for r in rows:
        assert r["decimation"] == cfg.decimation and r["update_every"] == cfg.update_every
        assert r["lags"] == round(cfg.lag_max_s / (cfg.decimation * 1e-3)) - round(cfg.lag_min_s / (cfg.decimation * 1e-3)) + 1
        assert r["us_per_tick"] > 0
    assert rows[0]["dof_over_1"] == 1.0
    assert rows[1]["dof_over_1"] == rows[1]["us_per_tick"] / rows[0]["us_per_tick"]
