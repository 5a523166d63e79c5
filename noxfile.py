"""Nox sessions for rlverify.

``nox`` alone runs the default sessions: ``suite`` (the fast tier and the tests marked slow, in one
pytest run), ``typecheck`` and ``lint``. The others are run by name: ``tests`` (the fast tier alone),
``slow`` (the tests marked slow alone: child processes sent signals, whole training runs, the long
catalogues), ``reference``, ``matrix``, ``sweep``, ``conformance``, ``regression``, ``docs``,
``bench``, ``mutation``, ``preset-timings``, and the scripts of ``tools/``: ``catalogue``,
``false_alarms``.

Wherever a session installs torch, it pins ``torch==2.13.0`` (TORCH below): the project itself accepts
any torch >= 2.10, but an unpinned install on a machine without torch downloads a CUDA build of several
GB. The ``matrix`` session also runs the equation and agent tests with ``torch==2.14.1``
(TORCH_NEXT) unless ``RLVERIFY_MATRIX_TORCH_NEXT=0``, which ``.ci/run`` sets unless told otherwise (on
the two-core machine that row's 5.5 GB install and tests take about 8 of CI's minutes). Arguments
after ``--`` go to the tool a session runs (``nox -s tests -- -k soft_update``).
"""

from __future__ import annotations

import os

import nox

nox.options.sessions = ["suite", "typecheck", "lint"]
nox.options.error_on_missing_interpreters = False

TORCH = os.environ.get("RLVERIFY_TORCH", "torch==2.13.0")
PYPROJECT = nox.project.load_toml("pyproject.toml")
REFERENCE_PYTHONS = ["3.10", "3.11", "3.12", "3.13"]
# The tests that need nothing but the base tier (torch-only cases in them are marked needs_torch).
REFERENCE_TESTS = [
    "tests/equations",
    "tests/testing/test_numpy_backend.py",
    "tests/testing/test_strategies.py",
    "tests/test_install_tiers.py",
]

# The second torch release CI tests: a CUDA build (with its nvidia-* wheels, about 5.5 GB installed)
# that runs on the CPU.
TORCH_NEXT = os.environ.get("RLVERIFY_TORCH_NEXT", "torch==2.14.1")
# What runs under TORCH_NEXT: the equations (both backends against each other, their contracts) and
# the agents (optimiser, autograd and checkpoint use), not the whole fast tier, to keep .ci/run short.
TORCH_NEXT_TESTS = ["tests/equations", "tests/agents"]
# Joint (numpy, gymnasium, torch) tuples that install together on Python 3.11: the oldest numpy and
# gymnasium with TORCH, and the newest pair with TORCH_NEXT. The newest pair with TORCH is what the
# `tests` session installs, so it is not run twice; the mixed tuples (oldest numpy with the newest
# gymnasium and the reverse) cost a fast tier each and are left to RLVERIFY_MATRIX_ALL=1, to keep
# .ci/run well under 45 minutes.
_TUPLES = [("1.26.4", "1.0.0", TORCH)]
if os.environ.get("RLVERIFY_MATRIX_TORCH_NEXT", "1") != "0":
    _TUPLES.append(("2.4.6", "1.4.0", TORCH_NEXT))
if os.environ.get("RLVERIFY_MATRIX_ALL"):
    _TUPLES += [("1.26.4", "1.4.0", TORCH), ("2.4.6", "1.0.0", TORCH), ("2.4.6", "1.4.0", TORCH)]
MATRIX = [
    nox.param(
        numpy, gymnasium, torch, id=f"numpy{numpy}-gymnasium{gymnasium}-{torch.replace('==', '')}"
    )
    for numpy, gymnasium, torch in _TUPLES
]

# The versions the conformance table (docs/conformance.json) is generated against; they install
# together with TORCH on Python 3.11 (TorchRL's compiled extension does not load against torch
# 2.13, which its losses and target updaters do not need).
CONFORMANCE = (
    "stable-baselines3==2.9.2",
    "tianshou==2.1.0",
    "torchrl==0.15.0",
    "tensordict==0.15.7",
)


def _groups(*names: str) -> list[str]:
    return [req for name in names for req in nox.project.dependency_groups(PYPROJECT, name)]


def _install_project(
    session: nox.Session, *groups: str, extra: tuple[str, ...] = (), torch: str = TORCH
) -> None:
    """torch (pinned) first, so that nothing else pulls a different build; then the project with
    every extra but the sweeps' (``[train]`` pulls ``[agents]`` and ``[torch]``)."""
    session.install(torch, *extra)
    session.install("-e", ".[train]", *_groups(*groups), *extra, torch)


# What pyproject.toml's addopts deselect (its -m): a session that passes its own -m must keep it.
_ADDOPTS: list[str] = PYPROJECT["tool"]["pytest"]["ini_options"]["addopts"]
_DESELECTED = _ADDOPTS[_ADDOPTS.index("-m") + 1]


def _pytest_workers() -> list[str]:
    # worksteal: a worker that runs out takes tests queued for the other, so one long test at the
    # end of a queue does not leave a core idle while the other works through the rest.
    return ["-n", os.environ.get("RLVERIFY_WORKERS", "2"), "--dist", "worksteal"]


@nox.session
def suite(session: nox.Session) -> None:
    """The fast tier and the tests marked ``slow`` in one pytest run: what ``tests`` and ``slow``
    run, in one environment, collected once, the two workers sharing the whole queue."""
    _install_project(session, "test")
    session.run("pytest", *_pytest_workers(), "-m", _DESELECTED, *session.posargs)


@nox.session
def tests(session: nox.Session) -> None:
    """The fast tier: every test of the default selection but those marked ``slow`` (about three
    minutes on two cores); ``-- -m slow`` and the like override the selection."""
    _install_project(session, "test")
    session.run("pytest", *_pytest_workers(), "-m", f"not slow and {_DESELECTED}", *session.posargs)


@nox.session
def slow(session: nox.Session) -> None:
    """The tests marked ``slow``: child processes sent signals, whole training runs and notebooks,
    the kit in child processes, the long catalogues of planted bugs (a few minutes)."""
    _install_project(session, "test")
    session.run("pytest", *_pytest_workers(), "-m", f"slow and {_DESELECTED}", *session.posargs)


@nox.session
def typecheck(session: nox.Session) -> None:
    """mypy --strict over the package, the tests and the benchmarks."""
    _install_project(session, "typecheck")
    session.run("mypy", *session.posargs)


@nox.session
def lint(session: nox.Session) -> None:
    """ruff check, ruff format --check, and the import contracts of pyproject.toml (lint-imports:
    the layers, and the independence of the two implementations)."""
    session.install(*_groups("lint"))
    session.run("ruff", "check", ".", *session.posargs)
    session.run("ruff", "format", "--check", ".")
    # lint-imports reads the package's imports from its source; it must be importable, not run.
    session.install("--no-deps", "-e", ".")
    session.run("lint-imports")


@nox.session(python=REFERENCE_PYTHONS)
def reference(session: nox.Session) -> None:
    """The base tier, ``pip install rlverify`` without extras, on every Python the machine has:
    the NumPy reference with its property tests, and the kit's NumPy backend, without torch. Like
    the matrix it looks for what breaks between releases, not for rare counterexamples (the fast
    tier runs the same tests with the full ``ci`` profile): the ``matrix`` profile, unless
    ``RLVERIFY_REFERENCE_PROFILE`` names another."""
    session.install("-e", ".", *_groups("reference"))
    session.env["HYPOTHESIS_PROFILE"] = os.environ.get("RLVERIFY_REFERENCE_PROFILE", "matrix")
    session.run(
        "python",
        "-c",
        "import importlib.util, sys; sys.exit(importlib.util.find_spec('torch') is not None)",
    )
    session.run(
        "pytest", *_pytest_workers(), *REFERENCE_TESTS, "-p", "no:cacheprovider", *session.posargs
    )


@nox.session(python="3.11")
@nox.parametrize(("numpy", "gymnasium", "torch"), MATRIX)
def matrix(session: nox.Session, numpy: str, gymnasium: str, torch: str) -> None:
    """The fast tier, less the tests marked slow, against each joint (numpy, gymnasium, torch)
    version tuple, on Python 3.11 (numpy 1.26 has no wheels for 3.13; torch 2.14.1 lies on these
    machines' disk for 3.11). Under TORCH_NEXT only TORCH_NEXT_TESTS run."""
    pins = (f"numpy=={numpy}", f"gymnasium=={gymnasium}")
    _install_project(session, "test", extra=pins, torch=torch)
    session.env["HYPOTHESIS_PROFILE"] = os.environ.get("RLVERIFY_MATRIX_PROFILE", "matrix")
    session.run(
        "python",
        "-c",
        "import numpy, gymnasium, torch; "
        "print('numpy', numpy.__version__, 'gymnasium', gymnasium.__version__, 'torch', "
        "torch.__version__)",
    )
    selected = TORCH_NEXT_TESTS if torch == TORCH_NEXT and not session.posargs else []
    # The tests marked slow (subprocesses sent signals, whole training runs, long catalogues)
    # exercise processes and files more than the numpy and gymnasium APIs: the fast tier runs them.
    marks = [] if session.posargs else ["-m", f"not slow and {_DESELECTED}"]
    session.run("pytest", *_pytest_workers(), *marks, *selected, *session.posargs)


@nox.session
def regression(session: nox.Session) -> None:
    """The four presets on seeds 0-4 as one sweep on a local Ray (``rlverify sweep presets``):
    fails naming every run below its threshold, and prints the sweep's report (minutes)."""
    _install_project(session, "sweep")
    session.run(
        "pytest", "-m", "regression", "tests/regression", "-p", "no:xdist", "-s", *session.posargs
    )


@nox.session
def sweep(session: nox.Session) -> None:
    """The tests that start Ray (``tests/sweep``, marked ``ray``): a local sweep, a two-node
    cluster on this machine, a worker and a driver killed mid-sweep (minutes)."""
    _install_project(session, "sweep")
    session.run("python", "-c", "import ray.tune")  # the tests skip without Ray; here it must be
    session.run("pytest", "-m", "ray", "tests/sweep", "-p", "no:xdist", *session.posargs)


@nox.session(python="3.11")
def conformance(session: nox.Session) -> None:
    """Stable-Baselines3's, Tianshou's and TorchRL's real code through rlverify.testing.adapters
    (``tests/conformance``, marked ``conformance``), and that docs/conformance.json, the docs'
    conformance table, is what these versions give (``python -m tests.conformance.rows --write``
    regenerates it). Each check runs once; a few minutes, most of it the install."""
    _install_project(session, "test", extra=CONFORMANCE)
    session.run(
        "pytest", "-m", "conformance", "tests/conformance", "-p", "no:xdist", *session.posargs
    )


@nox.session
def docs(session: nox.Session) -> None:
    """Build the Sphinx site; every warning is an error. Then read the built pages: a directive
    whose text reaches a page as prose is no Sphinx warning (tests/docs/test_built_pages.py)."""
    _install_project(session, "docs", extra=("pytest>=8",))
    session.run(
        "sphinx-build",
        "-W",
        "--keep-going",
        "-n",
        "-b",
        "html",
        "docs",
        "docs/_build/html",
        *session.posargs,
    )
    session.run(
        "pytest",
        "tests/docs/test_built_pages.py",
        "-p",
        "no:xdist",
        env={"RLVERIFY_DOCS_HTML": os.path.abspath("docs/_build/html")},
    )


@nox.session(name="preset-timings")
def preset_timings(session: nox.Session) -> None:
    """Train each preset once (seed 0, one thread) and rewrite docs/preset-timings.json, the
    source of the README's and the docs' preset tables (minutes; then update the tables, which
    tests/docs/test_preset_timings.py checks against it)."""
    _install_project(session)
    session.run(
        "python", "-m", "rlverify_docs.timings", *session.posargs, env={"PYTHONPATH": "docs/_ext"}
    )


@nox.session
def bench(session: nox.Session) -> None:
    """pytest-benchmark: each torch function against its reference, soft_update against
    Stable-Baselines3's polyak_update, and agent throughput against Stable-Baselines3."""
    _install_project(session, "bench")
    session.run(
        "pytest",
        "benchmarks",
        "-p",
        "no:xdist",
        "--benchmark-columns=min,median,mean,rounds",
        *session.posargs,
    )


@nox.session
def mutation(session: nox.Session) -> None:
    """Mutation testing of rlverify/reference and rlverify/torch with the equation tests (mutmut)."""
    _install_project(session, "test", "mutation")
    session.env["HYPOTHESIS_PROFILE"] = "mutation"  # derandomised, no shrinking
    # mutmut forks a worker per mutant; a forked torch thread pool can deadlock, so use one thread.
    session.env["OMP_NUM_THREADS"] = "1"
    session.run("mutmut", "run", *session.posargs)
    session.run("mutmut", "export-cicd-stats")
    session.run(
        "python", "-c", "import json; print(json.load(open('mutants/mutmut-cicd-stats.json')))"
    )
    session.run("mutmut", "results")


@nox.session
def catalogue(session: nox.Session) -> None:
    """The catalogue run (tools/catalogue.py): the kit on every catalogued buggy implementation,
    its detection rate and times; ``-- 50`` for fewer examples than the default 200."""
    _install_project(session, "test")
    session.run("python", "-m", "tools.catalogue", *session.posargs)


@nox.session
def false_alarms(session: nox.Session) -> None:
    """The false-alarm run (tools/false_alarms.py): the kit on every correct implementation the
    tests and the conformance rows hold, at 1000 examples; ``-- --only functions`` and the like."""
    _install_project(session, "test")
    session.run("python", "-m", "tools.false_alarms", *session.posargs)
