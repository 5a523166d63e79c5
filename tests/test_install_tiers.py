"""The install tiers: ``pip install rlverify`` alone gives the NumPy reference, the registry and the
kit's NumPy backend; the commands that need an extra say which one, in one line.

Each test runs a fresh interpreter in which the modules outside the tier cannot be imported, whatever
the test environment has installed, so the tests mean the same in the full environment and in the
torch-free ``reference`` nox session.
"""

from __future__ import annotations

import importlib.metadata
import json
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from packaging.requirements import Requirement

ROOT = Path(__file__).resolve().parent.parent

# Makes the top-level modules in BLOCKED unimportable, as if they were not installed.
_BLOCKER = """
import json, sys

BLOCKED = frozenset(json.loads({blocked!r}))


class _NotInstalled:
    def find_spec(self, name, path=None, target=None):
        if name.partition(".")[0] in BLOCKED:
            raise ModuleNotFoundError(f"No module named {{name!r}}", name=name)
        return None


sys.meta_path.insert(0, _NotInstalled())
"""


def _run(
    code: str, *, blocked: set[str] | frozenset[str] = frozenset(), cwd: Path = ROOT
) -> subprocess.CompletedProcess[str]:
    prelude = _BLOCKER.format(blocked=json.dumps(sorted(blocked)))
    return subprocess.run(
        [sys.executable, "-c", prelude + textwrap.dedent(code)],
        capture_output=True,
        text=True,
        cwd=cwd,
        check=False,
    )


def _base_requirements() -> list[Requirement]:
    tomllib = pytest.importorskip("tomllib")  # Python >= 3.11; 3.10 is covered by the others
    with (ROOT / "pyproject.toml").open("rb") as file:
        project = tomllib.load(file)["project"]
    return [Requirement(line) for line in project["dependencies"]]


def _closure(requirements: list[Requirement]) -> set[str]:
    """The installed distributions these requirements pull in, transitively (markers evaluated
    here, extras not taken)."""
    seen: set[str] = set()
    todo = [r for r in requirements if r.marker is None or r.marker.evaluate({"extra": ""})]
    while todo:
        name = todo.pop().name.lower().replace("_", "-")
        if name in seen:
            continue
        seen.add(name)
        for line in importlib.metadata.requires(name) or []:
            requirement = Requirement(line)
            if requirement.marker is None or requirement.marker.evaluate({"extra": ""}):
                todo.append(requirement)
    return seen


def _modules_outside(distributions: set[str]) -> set[str]:
    """The top-level modules of every installed distribution but these."""
    return {
        module
        for module, owners in importlib.metadata.packages_distributions().items()
        if not any(owner.lower().replace("_", "-") in distributions for owner in owners)
    }


_BASE_TIER = """
import sys

import rlverify
import rlverify.reference
import rlverify.registry
import rlverify.testing
import rlverify.testing.strategies
from rlverify import check_equation

try:
    import torch
except ModuleNotFoundError:
    pass
else:
    raise SystemExit("torch is importable: the blocker does not work")
report = check_equation(
    "dqn_td_target", rlverify.reference.dqn_td_target, backend="numpy", max_examples=5
)
assert report.dtypes == ("float64",), report
assert len(rlverify.registry.EQUATIONS) > 0
print(sorted(name for name in sys.modules if name.partition(".")[0] == "torch"))
"""


def test_the_base_tier_runs_on_its_declared_dependencies_alone() -> None:
    """Importing the reference, the registry and the kit, and a NumPy-backend check, need nothing
    but the standard library and what ``[project] dependencies`` pull in (numpy, hypothesis):
    every other installed distribution is made unimportable."""
    requirements = _base_requirements()
    assert sorted(r.name for r in requirements) == ["hypothesis", "numpy"]
    blocked = _modules_outside(_closure(requirements) | {"rlverify"}) | {"torch"}
    result = _run(_BASE_TIER, blocked=blocked)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "[]"


def test_the_base_tier_never_imports_torch_even_where_it_is_installed() -> None:
    """With every module importable, the same run leaves torch out of ``sys.modules``: nothing in
    the base tier imports it speculatively."""
    code = _BASE_TIER.replace("try:\n    import torch", "try:\n    import no_such_module_here")
    result = _run(code)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "[]"


_NOT_INSTALLED = {"torch", "gymnasium", "matplotlib", "tqdm"}


def _cli(*argv: str, cwd: Path = ROOT) -> subprocess.CompletedProcess[str]:
    code = f"""
    from rlverify.cli import main
    raise SystemExit(main({list(argv)!r}))
    """
    return _run(code, blocked=_NOT_INSTALLED, cwd=cwd)


@pytest.mark.parametrize(
    ("argv", "extra"),
    [
        pytest.param(("verify", "dqn_td_target"), "torch", id="verify"),
        pytest.param(("train", "dqn", "CartPole-v1", "--steps", "10"), "train", id="train"),
        pytest.param(("evaluate", "runs/nowhere"), "agents", id="evaluate"),
        pytest.param(("presets", "dqn"), "agents", id="presets"),
        pytest.param(("sweep", "dqn", "CartPole-v1", "--seeds", "0"), "sweep", id="sweep"),
        pytest.param(("report", "sweeps/nowhere"), "sweep", id="report"),
    ],
)
def test_a_command_that_needs_an_extra_names_it_in_one_line(
    argv: tuple[str, ...], extra: str, tmp_path: Path
) -> None:
    result = _cli(*argv, cwd=tmp_path)
    assert result.returncode == 2, result.stderr
    assert result.stdout == ""
    # Whichever missing module the command meets first, the line names the command's extra.
    assert result.stderr.splitlines() in [
        [f"rlverify {argv[0]}: error: {module} is not installed: pip install 'rlverify[{extra}]'"]
        for module in sorted(_NOT_INSTALLED)
    ]


@pytest.mark.slow
def test_check_with_the_numpy_backend_works_on_the_base_tier(tmp_path: Path) -> None:
    (tmp_path / "mine.py").write_text(
        "from rlverify.reference import dqn_td_target as td_target\n", encoding="utf-8"
    )
    numpy = _cli(
        "check", "mine.py:td_target", "--equation", "dqn_td_target", "--backend", "numpy",
        "--examples", "5", cwd=tmp_path,
    )  # fmt: skip
    assert numpy.returncode == 0, numpy.stderr
    torch = _cli(
        "check", "mine.py:td_target", "--equation", "dqn_td_target", "--backend", "torch",
        "--examples", "5", cwd=tmp_path,
    )  # fmt: skip
    assert torch.returncode == 2, torch.stderr
    assert torch.stderr.splitlines() == [
        "rlverify check: error: torch is not installed: pip install 'rlverify[torch]' "
        "(or check with --backend numpy)"
    ]


def test_importing_rlverify_torch_without_torch_says_which_extra() -> None:
    result = _run("import rlverify.torch\n", blocked={"torch"})
    assert result.returncode == 1
    last = result.stderr.strip().splitlines()[-1]
    assert last == (
        "ModuleNotFoundError: rlverify.torch needs torch, which is not installed: "
        "pip install 'rlverify[torch]'"
    )
