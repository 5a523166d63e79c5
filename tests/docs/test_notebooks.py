"""The tutorial notebooks run as shipped, so the tutorials stay true.

The docs build does not execute the notebooks in ``docs/tutorials/notebooks``. These tests do: each
notebook's code cells run in order, in one namespace, as a Jupyter kernel would run them, with the
notebook's own smoke budget (``FULL_RUN = False``), in a few seconds.
"""

from __future__ import annotations

import json
import re
import shutil
import tempfile
from pathlib import Path
from typing import Any

import matplotlib
import pytest

ROOT = Path(__file__).resolve().parents[2]
NOTEBOOKS = ROOT / "docs" / "tutorials" / "notebooks"
TUTORIALS = ("dqn-cartpole-acrobot", "ddpg-pendulum-mountaincar")


def _read(name: str) -> dict[str, Any]:
    document: dict[str, Any] = json.loads((NOTEBOOKS / f"{name}.ipynb").read_text("utf-8"))
    return document


def _code_cells(document: dict[str, Any]) -> list[str]:
    return ["".join(cell["source"]) for cell in document["cells"] if cell["cell_type"] == "code"]


def test_every_notebook_is_tested() -> None:
    """The notebooks on disk are the two tutorials' notebooks, and each page links its own."""
    assert sorted(path.stem for path in NOTEBOOKS.glob("*.ipynb")) == sorted(TUTORIALS)
    for name in TUTORIALS:
        page = (ROOT / "docs" / "tutorials" / f"{name}.md").read_text("utf-8")
        assert f"notebooks/{name}.ipynb" in page, f"{name}.md does not link its notebook"


@pytest.mark.parametrize("name", TUTORIALS)
def test_notebook_is_shipped_clean(name: str) -> None:
    """A Python 3 notebook without outputs, in plain Python (no magics), with the smoke budget on."""
    document = _read(name)
    assert document["nbformat"] == 4
    assert document["metadata"]["kernelspec"]["name"] == "python3"
    for cell in document["cells"]:
        if cell["cell_type"] == "code":
            assert cell["outputs"] == [], "commit the notebook without outputs"
            assert cell["execution_count"] is None
    cells = _code_cells(document)
    assert re.search(r"^FULL_RUN = False\b", cells[0], re.MULTILINE), "ship FULL_RUN = False"
    for source in cells:
        magics = [line for line in source.splitlines() if line.lstrip().startswith(("%", "!"))]
        assert not magics, f"IPython-only lines (the cells must be plain Python): {magics}"


@pytest.mark.slow
@pytest.mark.parametrize("name", TUTORIALS)
def test_notebook_runs(name: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Every code cell runs, in order, with the notebook's own smoke budget."""
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    monkeypatch.chdir(tmp_path)
    namespace: dict[str, Any] = {"__name__": "__main__"}
    try:
        for index, source in enumerate(_code_cells(_read(name))):
            exec(compile(source, f"{name}.ipynb, code cell {index + 1}", "exec"), namespace)
    finally:
        plt.close("all")
        if isinstance(namespace.get("RUNS"), Path):
            shutil.rmtree(namespace["RUNS"], ignore_errors=True)
    assert namespace["FULL_RUN"] is False
    # Jupyter runs a notebook in its own folder: nothing may be written there (the docs tree), only
    # into the temporary folder the notebook makes for its checkpoints.
    assert list(tmp_path.iterdir()) == [], "the notebook wrote into its working directory"
    runs = namespace["RUNS"]
    assert runs.is_absolute()
    assert runs.parent == Path(tempfile.gettempdir())
