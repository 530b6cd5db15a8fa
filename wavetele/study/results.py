"""A study's finished runs, and the selections tables and figures are drawn from.

Cells of a table or points of a figure are the runs that share the coordinates shown; the
other axes (e.g. seeds) are averaged over, and every output says which.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from wavetele.study.formatting import mean_of
from wavetele.study.plan import Plan, Run, selected
from wavetele.study.spec import Case, Output

__all__ = ["StudyResult"]


@dataclass
class StudyResult:
    plan: Plan
    store: Path  # the study folder (runs/<key>/ holds each run's record and kept series)
    done: list[tuple[Run, dict]] = field(default_factory=list)  # (run, metrics) of every finished run
    failed: list[tuple[Run, str]] = field(default_factory=list)

    @classmethod
    def collect(cls, plan: Plan, store: Path, records: dict[str, dict], failures: dict[str, str]) -> StudyResult:
        res = cls(plan, store)
        for run in plan.runs:
            if run.key in records:
                res.done.append((run, records[run.key]["metrics"]))
            else:
                res.failed.append((run, failures.get(run.key, "not run")))
        return res

    def runs(self, output: Output, at: dict[str | None, str] | None = None) -> list[tuple[Run, dict]]:
        """The finished runs an output shows at the coordinates ``at`` (axis → label; a ``None`` axis matches all)."""
        at = {a: v for a, v in (at or {}).items() if a is not None}
        return [(r, m) for r, m in self.done if selected(r.coords, output.where) and all(r.coords[a] == v for a, v in at.items())]

    def values(self, output: Output, metric: str, at: dict[str | None, str] | None = None) -> list:
        return [m.get(metric) for _, m in self.runs(output, at)]

    def mean(self, output: Output, metric: str, at: dict[str | None, str] | None = None) -> float | None:
        return mean_of(self.values(output, metric, at))

    def cases(self, output: Output, axis: str | None) -> list[Case]:
        """The cases of an axis that the output has runs for, in spec order (one ``None``-axis pseudo case)."""
        if axis is None:
            return [Case("", {})]
        labels = {r.coords[axis] for r, _ in self.runs(output)}
        return [c for c in self.plan.study.axis(axis).cases if c.label in labels]

    def averaged_axes(self, output: Output, shown: list[str | None]) -> list[str]:
        """Axes not shown by the output that still vary among its runs (their values are averaged)."""
        runs = self.runs(output)
        return [a.name for a in self.plan.study.axes if a.name not in shown and len({r.coords[a.name] for r, _ in runs}) > 1]
