"""The Foxglove layout that opens a run: positions, forces, delay (true vs identified), σ and Δ,
energy, packet fates, link state and the log.

Topic names carry the session (``/wavetele/<session>/state/slave``) and Foxglove layouts
cannot substitute one, so the layout is built for a session: ``wavetele export --foxglove
--layout FILE`` writes the one of the exported recording, and ``docs/foxglove/wavetele.json``
is this layout for the shipped ``recordings/sample.mcap`` (session ``sample``). Import it in
Foxglove with *Layouts → Import from file*. The same topics and fields serve a live view.
"""

from __future__ import annotations

from collections.abc import Mapping

__all__ = ["FATES", "PANELS", "layout"]

FATES = ("delivered", "loss", "blackout", "queue", "trace-loss")
# (panel id, title, [(role or topic suffix, field, label)]): state fields are expanded per DOF
PANELS: tuple[tuple[str, str, tuple[tuple[str, str, str], ...]], ...] = (
    (
        "Plot!positions",
        "Positions (m)",
        (("master", "ref", "reference"), ("master", "x", "master x"), ("slave", "x_d", "slave x_d"), ("slave", "x", "slave x")),
    ),
    (
        "Plot!forces",
        "Forces (N)",
        (
            ("master", "f_operator", "operator"),
            ("master", "f_feedback", "feedback"),
            ("slave", "f_actuator", "actuator"),
            ("slave", "f_env", "environment"),
        ),
    ),
    (
        "Plot!delay",
        "Delay (s): true vs identified",
        (
            ("truth:forward", "applied_delay_s", "true m→s (netem)"),
            ("slave", "tau_hat", "identified at slave"),
            ("truth:backward", "applied_delay_s", "true s→m (netem)"),
            ("master", "tau_hat", "identified at master"),
        ),
    ),
    (
        "Plot!sigma",
        "σ (1/s) and Δ (√W·s)",
        (
            ("slave", "sigma", "σ slave"),
            ("slave", "delta", "Δ slave"),
            ("master", "sigma", "σ master"),
            ("master", "delta", "Δ master"),
        ),
    ),
    (
        "Plot!energy",
        "Channel energy (J)",
        (
            ("master", "e_in", "master in"),
            ("master", "e_out", "master out"),
            ("slave", "e_in", "slave in"),
            ("slave", "e_out", "slave out"),
        ),
    ),
    (
        "Plot!fates",
        "Packet fates (count since start)",
        tuple(("netem", f"directions.{d}.fates.{f}", f"{d[:3]} {f}") for d in ("forward", "backward") for f in FATES),
    ),
)


def _paths(session: str, role: str, field: str, label: str, state: Mapping[str, Mapping[str, dict]]) -> list[dict]:
    base = f"/wavetele/{session}"
    if role.startswith("truth:"):
        direction = role.split(":", 1)[1]
        values = [(f'{base}/netem/truth{{dir=="{direction}"}}.{field}', label)]
    elif role == "netem":
        values = [(f"{base}/netem/state.{field}", label)]
    else:
        props = state.get(role)
        prop = None if props is None else props.get(field)
        if props is not None and prop is None:
            return []  # this run's telemetry has no such field (e.g. σ in a mode without it)
        if prop is not None and prop.get("type") == "array":
            n = int(prop.get("maxItems", 1))
            values = [(f"{base}/state/{role}.{field}[{i}]", f"{label}[{i}]") for i in range(n)]
        else:
            values = [(f"{base}/state/{role}.{field}", label)]
    return [{"value": v, "enabled": True, "timestampMethod": "receiveTime", "label": text} for v, text in values]


def _plot(title: str, paths: list[dict]) -> dict:
    return {
        "foxglovePanelTitle": title,
        "paths": paths,
        "showXAxisLabels": True,
        "showYAxisLabels": True,
        "showLegend": True,
        "legendDisplay": "floating",
        "showPlotValuesInLegend": False,
        "isSynced": True,
        "xAxisVal": "timestamp",
        "sidebarDimension": 240,
    }


def _row(*ids: str) -> str | dict:
    if len(ids) == 1:
        return ids[0]
    return {"direction": "row", "first": ids[0], "second": _row(*ids[1:]), "splitPercentage": 100 / len(ids)}


def layout(session: str, state: Mapping[str, Mapping[str, dict]] | None = None) -> dict:
    """The layout for ``session``; ``state`` (role → its state schema's properties) expands n-DOF fields
    into ``.x[0]``, ``.x[1]``… and drops fields a run does not have (without it: one DOF, every field)."""
    state = state or {}
    config: dict[str, dict] = {}
    for pid, title, series in PANELS:
        config[pid] = _plot(title, [p for role, field, label in series for p in _paths(session, role, field, label, state)])
    config["StateTransitions!link"] = {
        "foxglovePanelTitle": "Link: peer alive, hold/fade flags",
        "paths": [
            {"value": f"/wavetele/{session}/state/{role}.{field}", "timestampMethod": "receiveTime", "label": f"{role} {field}"}
            for role in ("master", "slave")
            for field in ("peer_alive", "flags")
        ],
        "isSynced": True,
    }
    config["RosOut!log"] = {
        "foxglovePanelTitle": "Log",
        "searchTerms": [],
        "minLogLevel": 1,
        "topicToRender": f"/wavetele/{session}/log",
    }
    return {
        "configById": config,
        "globalVariables": {},
        "userNodes": {},
        "playbackConfig": {"speed": 1},
        "layout": {
            "direction": "column",
            "first": _row("Plot!positions", "Plot!forces", "Plot!delay"),
            "second": {
                "direction": "column",
                "first": _row("Plot!sigma", "Plot!energy", "Plot!fates"),
                "second": _row("StateTransitions!link", "RosOut!log"),
                "splitPercentage": 70,
            },
            "splitPercentage": 40,
        },
    }
