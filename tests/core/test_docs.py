"""The docs say what the code does: defaults they quote, and where their measured figures come from."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

from twopoint.experiments.corpus import CorpusConfig
from twopoint.experiments.demo import DemoConfig

DOCS = Path(__file__).resolve().parents[2] / "docs"


def test_field_world_quotes_the_survey_laps_corpus_and_demo_use() -> None:
    text = (DOCS / "field_world.md").read_text()
    quoted = {int(n) for n in re.findall(r"survey_laps=(\d+)", text)}
    assert quoted == {int(CorpusConfig().survey_laps)} == {int(DemoConfig().survey_laps)}


def test_every_measured_section_names_its_commit_or_results_file() -> None:
    """Figures nobody re-measures say which code they were measured on (a commit of this
    repository) or the benchmarks/results/*.json they come from."""
    root = DOCS.parent
    git = subprocess.run(["git", "-C", str(root), "rev-parse"], capture_output=True)
    if git.returncode != 0:
        pytest.skip("not a git checkout")
    headings = [
        (p.name, ln)
        for p in sorted(DOCS.glob("*.md"))
        for ln in p.read_text().splitlines()
        if ln.startswith("#") and "Measured" in ln
    ]
    assert headings
    for name, ln in headings:
        commits = re.findall(r"commit ([0-9a-f]{7,40})\b", ln)
        results = re.findall(r"benchmarks/results/[\w.-]+\.json", ln)
        assert commits or results, f"{name}: {ln}"
        for c in commits:
            ok = subprocess.run(["git", "-C", str(root), "cat-file", "-e", f"{c}^{{commit}}"])
            assert ok.returncode == 0, f"{name}: {c} is not a commit of this repository"
        for r in results:
            assert (root / r).is_file(), f"{name}: {r}"
