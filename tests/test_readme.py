"""Every ```python block of README.md runs as pasted, on its own, in a fresh interpreter from the repository root.

A block that builds on an earlier one says so in its first line, as a
comment naming it: ``# continues block N`` (N counts the README's python
blocks from 1); the test then runs block N (and whatever that one continues)
before it. Any other block must stand alone.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
CONTINUES = re.compile(r"#\s*continues block (\d+)")


def python_blocks(text: str) -> list[tuple[int, str]]:
    """(line of the opening fence, code) of each ```python block."""
    blocks, lines, start = [], text.splitlines(), None
    for number, line in enumerate(lines, start=1):
        if start is None and line.strip() == "```python":
            start, body = number, []
        elif start is not None and line.strip() == "```":
            blocks.append((start, "\n".join(body) + "\n"))
            start = None
        elif start is not None:
            body.append(line)
    return blocks


BLOCKS = python_blocks(README.read_text(encoding="utf-8"))


def program(index: int) -> str:
    """Block ``index`` (0-based) preceded by the blocks it continues."""
    code = BLOCKS[index][1]
    first = code.lstrip().splitlines()[0] if code.strip() else ""
    found = CONTINUES.match(first)
    if not found:
        return code
    earlier = int(found.group(1)) - 1
    assert 0 <= earlier < index, f"block {index + 1} continues block {earlier + 1}, which is not an earlier block"
    return program(earlier) + code


def test_the_readme_has_python_blocks():
    """The parser finds the README's examples (a renamed fence would silently test nothing)."""
    assert len(BLOCKS) >= 3


@pytest.mark.parametrize("index", range(len(BLOCKS)), ids=[f"line{line}" for line, _ in BLOCKS])
def test_readme_block_runs_as_pasted(index):
    """The block (with what it declares it continues) exits 0 in a fresh interpreter."""
    env = {**os.environ, "MPLBACKEND": "Agg", "PYTHONPATH": str(ROOT)}
    done = subprocess.run([sys.executable, "-c", program(index)], cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, f"README block at line {BLOCKS[index][0]} failed:\n{done.stderr[-3000:]}"
