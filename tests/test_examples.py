"""Every script in examples/ runs as a user would run it, and prints what it promises."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
EXAMPLES = sorted((REPO / "examples").glob("*.py"))

EXPECTED = {
    "five_bar.py": ["closure residual", "mobility 2", "FD(ID)", "passive fall"],
    "paper_inverse_dynamics.py": ["max |tau_i|", "generic route vs closed form", "mobility 3"],
}
"""Lines each example must print (a new example must be added here too)."""


def test_every_example_is_checked():
    """The table above covers exactly the scripts in examples/."""
    assert sorted(EXPECTED) == [path.name for path in EXAMPLES]


@pytest.mark.parametrize("script", EXAMPLES, ids=lambda p: p.name)
def test_example_runs(script):
    """The script exits 0 from the repository root, with no error output, and prints its results."""
    result = subprocess.run(
        [sys.executable, str(script)], cwd=REPO, capture_output=True, text=True, timeout=300,
        env=dict(os.environ, PYTHONPATH=str(REPO)),
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    assert result.stderr == ""
    for words in EXPECTED[script.name]:
        assert words in result.stdout, (words, result.stdout)
