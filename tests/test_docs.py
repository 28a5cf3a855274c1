"""The generated spec reference is in step with pfctl/spec.py."""

from pathlib import Path

from pfctl.specdoc import render

ROOT = Path(__file__).resolve().parents[1]


def test_spec_reference_is_current():
    text = (ROOT / "docs" / "spec.md").read_text()
    assert text.strip() == render().strip(), "run: python -m pfctl.specdoc > docs/spec.md"
