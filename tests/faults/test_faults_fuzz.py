"""The fuzzing target, bounded in time for the default run (20 s; ``WAVETELE_FUZZ_S`` for more).

The default engine is the structure-aware mutation fuzzer (pure Python, seeded: a failure
reproduces from the seed). When atheris is importable, a coverage-guided run of the same
target follows, in a subprocess (libFuzzer owns the process and exits on a crash).
"""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import pytest
from faults.fuzz_packets import Target, mutation_fuzz

ROOT = Path(__file__).resolve().parents[2]
BUDGET_S = float(os.environ.get("WAVETELE_FUZZ_S", "20"))


@pytest.mark.timeout(BUDGET_S + 60)
def test_mutation_fuzz_breaks_no_invariant():
    seed = int(os.environ.get("WAVETELE_FUZZ_SEED", "0"))
    t = mutation_fuzz(BUDGET_S * (0.5 if importlib.util.find_spec("atheris") else 1.0), seed=seed)
    assert t.cases > 10_000, f"only {t.cases} inputs: the fuzzer is too slow to mean anything"


def test_seed_corpus_passes_the_target():
    from faults.fuzz_packets import seed_corpus

    t = Target()
    for data in seed_corpus():
        t(data)
    assert t.cases == len(seed_corpus())


@pytest.mark.skipif(importlib.util.find_spec("atheris") is None, reason="atheris is not installed (optional engine)")
@pytest.mark.timeout(BUDGET_S + 60)
def test_atheris_coverage_guided_run(tmp_path):
    corpus = tmp_path / "corpus"
    subprocess.run([sys.executable, "-m", "faults.fuzz_packets", "--write-corpus", str(corpus)], cwd=ROOT / "tests", check=True)
    seconds = max(1, round(BUDGET_S / 2))
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "faults.fuzz_packets",
            f"-max_total_time={seconds}",
            "-rss_limit_mb=2048",
            f"-artifact_prefix={tmp_path}/",
            str(corpus),
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=seconds + 50,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    assert "Done" in r.stderr, r.stderr[-2000:]
