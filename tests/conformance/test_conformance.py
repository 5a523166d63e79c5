"""Every row of the conformance table gives what it says: the library's code agrees with the
reference, or deviates by design and the kit names how (nox -s conformance)."""

from __future__ import annotations

import importlib.util

import pytest

from tests.conformance.rows import ROWS, TABLE, Row, render, result, table

pytestmark = [pytest.mark.conformance, pytest.mark.needs_torch]


def _installed(row: Row) -> bool:
    module = {"stable-baselines3": "stable_baselines3"}.get(row.package or "", row.package)
    return module is None or importlib.util.find_spec(module) is not None


@pytest.mark.parametrize("row", ROWS, ids=lambda row: row.id)
def test_each_library_component_agrees_or_deviates_as_the_table_says(row: Row) -> None:
    if not _installed(row):
        pytest.skip(f"{row.package} is not installed (nox -s conformance installs it)")
    verdict, bugs = result(row)
    assert verdict == row.expected, bugs
    assert bugs[: len(row.expected_bugs)] == row.expected_bugs


def test_the_table_covers_three_libraries_and_cleanrl_with_both_checks() -> None:
    assert {row.library for row in ROWS} == {"Stable-Baselines3", "Tianshou", "TorchRL", "CleanRL"}
    for library in ("Stable-Baselines3", "Tianshou", "TorchRL"):
        kinds = {row.checked_as.split()[-1] for row in ROWS if row.library == library}
        assert {"soft_update", "step"} <= kinds
    assert all(row.why for row in ROWS if row.expected == "deviates")


def test_the_docs_table_is_what_these_versions_give() -> None:
    """docs/conformance.json, from which the docs' table is built, is not stale (the rows' checks
    ran above; each runs once). Regenerate it with ``python -m tests.conformance.rows --write``."""
    missing = [row.package for row in ROWS if not _installed(row)]
    if missing:
        pytest.skip(f"{', '.join(sorted(set(map(str, missing))))} not installed")
    assert TABLE.read_text(encoding="utf-8") == render(table()), (
        f"{TABLE} is stale: run python -m tests.conformance.rows --write"
    )
