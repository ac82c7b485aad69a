"""Every ``netcapture ...`` command in the README's and docs' shell blocks parses with today's CLI:
a renamed option or a changed type shows up here, not on a user's machine. Parsing checks each
option's name and type (values such as ``--set`` strings are read when the command runs). The
README's Python blocks run as a user's scripts (slow set: about 30 s)."""

from __future__ import annotations

import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from train.cli import build_parser

REPO = Path(__file__).resolve().parents[1]
DOCS = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]


def _commands(path: Path) -> list[str]:
    """The ``netcapture`` lines of the file's ```bash blocks, continuations joined, comments and
    placeholders (``<time>``) replaced."""
    out = []
    for block in re.findall(r"```bash\n(.*?)```", path.read_text(), re.S):
        for line in block.replace("\\\n", " ").splitlines():
            line = line.split("  #")[0].strip()
            if line.startswith("netcapture "):
                out.append(re.sub(r"<[^>]+>", "X", line))
    return out


COMMANDS = [(p.relative_to(REPO).as_posix(), c) for p in DOCS for c in _commands(p)]


def test_the_readme_has_its_commands() -> None:
    # The extraction itself: the README's simulate, train and evaluate blocks.
    readme = [c for f, c in COMMANDS if f == "README.md"]
    assert len(readme) >= 12
    assert {c.split()[1] for c in readme} >= {"simulate", "train", "evaluate"}


@pytest.mark.parametrize(("doc", "command"), COMMANDS)
def test_a_documented_command_parses(doc: str, command: str) -> None:
    try:
        build_parser().parse_args(shlex.split(command)[1:])
    except SystemExit as exc:  # argparse's way of refusing
        pytest.fail(f"{doc}: {command!r} does not parse (exit {exc.code})")


PYTHON_BLOCKS = re.findall(r"```python\n(.*?)```", (REPO / "README.md").read_text(), re.S)


@pytest.mark.slow
@pytest.mark.parametrize("block", range(len(PYTHON_BLOCKS)))
def test_a_readme_python_block_runs_as_a_script(block: int, tmp_path: Path) -> None:
    """Each block as a script under a main guard (the README says the sharded env needs one),
    run from a folder outside the repo, as an installed user would."""
    assert len(PYTHON_BLOCKS) >= 2  # the env's and the SB3 evaluation's
    body = "".join(f"    {line}\n" for line in PYTHON_BLOCKS[block].splitlines())
    script = tmp_path / "snippet.py"
    script.write_text(f"if __name__ == '__main__':\n{body}")
    r = subprocess.run(
        [sys.executable, str(script)], capture_output=True, text=True, timeout=600, cwd=tmp_path
    )
    assert r.returncode == 0, r.stderr[-3000:]
