"""The scenario reference in docs/ is generated from the code; it must not go stale."""

from pathlib import Path

from wavetele.common.scenario import reference_table

ROOT = Path(__file__).resolve().parents[2]


def test_scenario_reference_is_up_to_date():
    doc = (ROOT / "docs" / "scenario-reference.md").read_text(encoding="utf-8")
    assert reference_table() in doc, "regenerate with: wavetele scenario reference > docs/scenario-reference.md"


def test_every_scenario_key_is_documented():
    undocumented = [line.split("|")[1].strip() for line in reference_table().splitlines()[2:] if line.rstrip().endswith("|  |")]
    assert not undocumented, f"keys without a doc string: {undocumented}"


def test_readme_python_example_runs_on_the_sample_recording(capsys):
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    block = readme.split("```python\n", 1)[1].split("```", 1)[0]
    scope: dict = {}
    exec(compile(block.replace("recordings/sample.mcap", str(ROOT / "recordings" / "sample.mcap")), "README.md", "exec"), scope)
    assert scope["x_s"].size > 0 and "slave.x" in scope["series"]
    assert capsys.readouterr().out.strip(), "the loop over messages printed nothing"
