"""The docs, followed literally: every Python and C snippet runs (compiles) as printed, the
quick start's commands run as printed, and every TOML snippet is a valid plan or rig table."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
import tomllib
from dataclasses import dataclass
from pathlib import Path

import pytest

from imulab.data.plans import SweepPlan
from imulab.rig.config import PortsConfig

from .conftest import REPO

# Its module-scoped fixtures are built once: all its tests on one worker.
pytestmark = pytest.mark.xdist_group("docs")

DOCS = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]
FENCE = re.compile(r"^```(\w*)\n(.*?)^```", re.MULTILINE | re.DOTALL)
VENV_BIN = Path(sys.executable).parent


@dataclass(frozen=True)
class Snippet:
    doc: Path
    language: str
    code: str

    def __str__(self) -> str:
        first = self.code.strip().splitlines()[0] if self.code.strip() else ""
        return f"{self.doc.relative_to(REPO)}: {self.language} `{first[:50]}`"


def snippets(language: str) -> list[Snippet]:
    return [
        Snippet(doc, lang, code)
        for doc in DOCS
        for lang, code in FENCE.findall(doc.read_text())
        if lang == language
    ]


def is_quick_start_command(snippet: Snippet) -> bool:
    """A shell block of commands to type (the quick start's), not a synopsis of options."""
    lines = [ln for ln in snippet.code.splitlines() if ln.strip()]
    return bool(lines) and all(ln.startswith(".venv/bin/imulab ") for ln in lines)


@pytest.fixture(scope="module")
def workdir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A folder where the quick start's commands have run, as a reader's would be."""
    folder = tmp_path_factory.mktemp("docs")
    commands = [s for s in snippets("sh") if is_quick_start_command(s)]
    assert commands, "the quick start lists its commands in a sh block"
    for snippet in commands:
        for line in snippet.code.splitlines():
            if not line.strip():
                continue
            argv = line.split("#")[0].split()
            argv[0] = str(VENV_BIN / "imulab")
            done = subprocess.run(argv, cwd=folder, capture_output=True, text=True, timeout=300)
            assert done.returncode == 0, f"{snippet.doc.name}: {line}\n{done.stderr}"
    for made in ("run.csv", "calibration.json", "imu_calibration.h"):
        assert (folder / made).is_file(), f"the quick start's commands did not write {made}"
    return folder


@pytest.mark.parametrize("snippet", snippets("python"), ids=str)
def test_python_snippet_runs_as_printed(snippet: Snippet, workdir: Path) -> None:
    done = subprocess.run(
        [sys.executable, "-c", snippet.code],
        cwd=workdir,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, f"{snippet}:\n{done.stderr}"


@pytest.mark.parametrize("snippet", snippets("c"), ids=str)
def test_c_snippet_compiles_as_printed(snippet: Snippet, workdir: Path, tmp_path: Path) -> None:
    gcc = shutil.which("gcc")
    assert gcc is not None, "gcc is part of the lab machine's toolchain"
    source = tmp_path / "snippet.c"
    source.write_text(snippet.code)
    done = subprocess.run(
        [gcc, "-std=c99", "-Wall", "-Wextra", "-Werror", "-I", str(workdir), "-c", str(source)],
        cwd=tmp_path,
        capture_output=True,
        text=True,
    )
    assert done.returncode == 0, f"{snippet}:\n{done.stderr}"


@pytest.mark.parametrize("snippet", snippets("toml"), ids=str)
def test_toml_snippet_is_what_it_says(snippet: Snippet) -> None:
    data = tomllib.loads(snippet.code)
    if "ports" in data:
        PortsConfig.model_validate(data["ports"])
    else:  # a plan file
        SweepPlan.model_validate(data)


def test_the_docs_have_snippets_of_each_kind() -> None:
    assert len(snippets("python")) >= 3 and snippets("c") and len(snippets("toml")) >= 2
