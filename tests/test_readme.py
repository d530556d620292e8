"""The README's Python blocks run as written, and CI runs exactly the README's test command."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()
SKIP_MARK = "<!-- not run by the tests:"  # placed on the line before a block that trains for minutes


def section_code(heading: str, language: str) -> str:
    section = README.split(f"## {heading}", 1)[1].split("\n## ", 1)[0]
    return re.search(rf"```{language}\n(.*?)```", section, re.S).group(1)


def python_blocks() -> list:
    """Every ```python block with the heading it stands under, marked skip where the README says it is not run."""
    blocks, heading = [], "top"
    lines = README.splitlines()
    for number, line in enumerate(lines):
        if line.startswith("#"):
            heading = line.lstrip("# ").strip()
        if line.strip() == "```python" and heading != "Quickstart":  # the quickstart has a test of its own
            end = lines.index("```", number + 1)
            skipped = number > 0 and lines[number - 1].startswith(SKIP_MARK)
            marks = [pytest.mark.skip(reason=lines[number - 1])] if skipped else []
            blocks.append(pytest.param("\n".join(lines[number + 1 : end]), id=f"{heading}:{number + 1}", marks=marks))
    return blocks


@pytest.mark.parametrize("code", python_blocks())
def test_python_block_runs_as_written(code, capsys):
    exec(compile(code, "README block", "exec"), {})
    capsys.readouterr()


def test_quickstart_is_short_and_says_what_it_prints(capsys):
    code = section_code("Quickstart", "python")
    assert len(code.strip().splitlines()) <= 15
    exec(compile(code, "README quickstart", "exec"), {})
    printed = capsys.readouterr().out
    assert "(40,)" in printed and "mean_length" in printed and "received" in printed


def test_ci_runs_the_readme_test_command():
    lines = section_code("Set-up", "bash").strip().splitlines()
    test_command = lines[-1].split("&& ")[-1]
    ci = (ROOT / ".ci" / "run").read_text().strip().splitlines()
    assert ci[-1] == test_command
    assert any("torch==2.13.0" in line for line in ci) and any('".[dev]"' in line for line in ci)
