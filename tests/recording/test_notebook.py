"""docs/notebooks/recording.ipynb runs top to bottom on a real IPython kernel and shows what the library computes.

The notebook is executed with nbclient on an ipykernel started from this interpreter (a kernel spec written
here, so a ``python3`` kernel of another environment on the machine cannot stand in), over IPC sockets in a
temporary folder, from the notebook's own folder (its relative path to ``recordings/sample.mcap``). Any
cell error fails the test with the cell's traceback. Then its outputs are checked: one PNG per figure cell,
and the summary cell's numbers equal to those of ``common/metrics.py`` and of the analysis' truth counts.
The notebook is committed without outputs: its four figures are ≈ 250 KB of PNG, ≈ 330 KB as base64 in
an 18 KB file, twice the recording they are drawn from, and a new copy in history with every change,
for what executing it regenerates in seconds. A test checks that the committed file holds none.
"""

from __future__ import annotations

import base64
import json
import sys
from pathlib import Path

import nbformat
import pytest
from jupyter_client.kernelspec import KernelSpecManager
from jupyter_client.manager import AsyncKernelManager
from nbclient import NotebookClient
from wavetele.common.metrics import compute_metrics

from wavetele.analysis.analyze import truth_stats
from wavetele.recording.reader import Recording
from wavetele.recording.series import truth_table

ROOT = Path(__file__).resolve().parents[2]
NOTEBOOK = ROOT / "docs" / "notebooks" / "recording.ipynb"
SAMPLE = ROOT / "recordings" / "sample.mcap"
FIGURES = 4  # tracking, delay, energy/σ/Δ, packet fates


def _kernel(tmp: Path) -> AsyncKernelManager:
    """An ipykernel of this very interpreter (the one wavetele is installed in), talking over IPC, not TCP."""
    spec = tmp / "kernels" / "wavetele-test"
    spec.mkdir(parents=True)
    argv = [sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"]
    (spec / "kernel.json").write_text(json.dumps({"argv": argv, "display_name": "wavetele test", "language": "python"}))
    specs = KernelSpecManager(kernel_dirs=[str(tmp / "kernels")], ensure_native_kernel=False)
    return AsyncKernelManager(kernel_name="wavetele-test", kernel_spec_manager=specs, transport="ipc", ip=str(tmp / "kernel"))


@pytest.fixture(scope="module")
def executed(tmp_path_factory: pytest.TempPathFactory) -> nbformat.NotebookNode:
    tmp = tmp_path_factory.mktemp("notebook")
    mp = pytest.MonkeyPatch()
    try:
        # a hermetic kernel: no IPython profile or startup files of the user, the notebook's own default recording,
        # matplotlib's inline backend (an MPLBACKEND=Agg from outside would silently draw nothing)
        mp.setenv("IPYTHONDIR", str(tmp / "ipython"))
        mp.setenv("JUPYTER_RUNTIME_DIR", str(tmp / "runtime"))
        mp.delenv("WAVETELE_RECORDING", raising=False)
        mp.delenv("MPLBACKEND", raising=False)
        nb = nbformat.read(NOTEBOOK, as_version=4)
        client = NotebookClient(
            nb,
            km=_kernel(tmp),
            timeout=60,  # per cell
            startup_timeout=30,
            resources={"metadata": {"path": str(NOTEBOOK.parent)}},
        )
        # raises CellExecutionError (with the cell and its traceback) on any error; cleanup_kc: the kernel manager
        # is ours, so nbclient would leave the kernel running and its sockets open without it
        client.execute(cleanup_kc=True)
    finally:
        mp.undo()
    return nb


def _outputs(nb: nbformat.NotebookNode) -> list[dict]:
    return [o for c in nb.cells if c.cell_type == "code" for o in c.outputs]


def test_the_committed_notebook_has_no_outputs():
    nb = nbformat.read(NOTEBOOK, as_version=4)
    nbformat.validate(nb)
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert code, "no code cell"
    dirty = [i for i, c in enumerate(nb.cells) if c.cell_type == "code" and (c.outputs or c.execution_count is not None)]
    assert not dirty, f"cells {dirty} of {NOTEBOOK.name} hold outputs: clear them before committing (outputs stay out of git)"


@pytest.mark.slow
@pytest.mark.timeout(120)
def test_notebook_runs_and_draws_every_figure(executed: nbformat.NotebookNode):
    outs = _outputs(executed)
    assert not [o for o in outs if o.output_type == "error"]
    # a warning in a cell (a deprecated call, a glyph matplotlib cannot draw) lands on stderr: the reader would see it
    stderr = [o.text for o in outs if o.output_type == "stream" and o.name == "stderr"]
    assert not stderr, f"the notebook wrote to stderr: {stderr}"
    pngs = [base64.b64decode(o.data["image/png"]) for o in outs if "image/png" in o.get("data", {})]
    assert len(pngs) == FIGURES, f"{len(pngs)} figures shown, expected {FIGURES}"
    for png in pngs:
        assert png.startswith(b"\x89PNG\r\n\x1a\n")
        assert len(png) > 10_000, "a figure this small has nothing drawn in it"
    code = [c for c in executed.cells if c.cell_type == "code"]
    assert all(c.execution_count is not None for c in code), "a code cell was not executed"


@pytest.mark.slow
@pytest.mark.timeout(120)
def test_notebook_numbers_are_the_library_s(executed: nbformat.NotebookNode):
    """The notebook computes tracking, delay identification and energy itself, in plain numpy, so its readers
    see the definitions; they must be those of ``compute_metrics`` (and the fates those of ``wavetele analyze``)."""
    cells = [c for c in executed.cells if "summary" in c.metadata.get("tags", [])]
    assert len(cells) == 1, "exactly one cell is tagged summary"
    text = "".join(o.text for o in cells[0].outputs if o.output_type == "stream" and o.name == "stdout")
    summary = json.loads(text)

    rec = Recording(SAMPLE)
    sc = rec.scenario()
    assert sc is not None
    metrics = compute_metrics(
        rec.series(), mode=sc.control.mode, max_position_m=sc.stability.max_position_m, growth_ratio=sc.stability.growth_ratio
    )
    assert summary["recording"] == SAMPLE.name
    assert summary["session"] == rec.session == "sample"
    assert summary["mode"] == sc.control.mode
    assert summary["duration_s"] == pytest.approx(rec.duration_s, rel=1e-12)
    for key in ("tracking_rmse", "raw_rmse", "delay_id_rmse_s", "channel_energy_min"):
        assert metrics[key] is not None, key
        assert summary[key] == pytest.approx(metrics[key], rel=1e-9, abs=1e-12), key
    assert 0 < summary["tracking_rmse"] < summary["raw_rmse"], "aligning by the true delay should shrink the error"

    truth = truth_table(rec)
    for d, link in (("m2s", "forward"), ("s2m", "backward")):
        assert summary["fates"][link] == truth_stats(truth[d])["fates"], link
