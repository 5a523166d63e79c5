"""The table of the bugs the kit names is generated from the registry, and the guide that shows it
lists none by hand (a hand-written table was a fifth place to edit for a new equation, and drifted:
it gave ``hard_update`` four bugs and ``ddpg_critic_target`` ``sign_flipped``)."""

from __future__ import annotations

import re
from pathlib import Path

from rlverify_docs import pages
from rlverify_docs.tests_ast import read_tests

from rlverify.registry import EQUATIONS, get_equation

ROOT = Path(__file__).resolve().parents[2]
GUIDE = ROOT / "docs" / "verify-your-own.md"


def _bug_rows(text: str) -> dict[str, list[str]]:
    """Function name -> the bug names of its row, from the index's bug table."""
    table = text[text.index(f".. _{pages.BUGS_LABEL}:") :]
    rows = re.findall(r"^     - ``(\w+)``\n     - (.*)$", table, flags=re.MULTILINE)
    return {name: re.findall(r"``(\w+)``", bugs) for name, bugs in rows}


def test_the_index_lists_every_equation_with_every_bug_it_names() -> None:
    """One row per registered equation, in the registry's order, with each distinct bug name of its
    record once."""
    index = pages.render_index(EQUATIONS, read_tests(ROOT))
    rows = _bug_rows(index.text)
    assert list(rows) == [equation.name for equation in EQUATIONS]
    for equation in EQUATIONS:
        assert rows[equation.name] == list(dict.fromkeys(bug.bug for bug in equation.bugs))
    assert rows["q_learning_update"].count("simultaneous_update") == 1  # two formulas, one name


def test_the_guide_refers_to_the_generated_table_and_lists_no_equation_by_hand() -> None:
    text = GUIDE.read_text("utf-8")
    assert f"<{pages.BUGS_LABEL}>`" in text
    names = {equation.name for equation in EQUATIONS}
    hand_rows = [
        line
        for line in text.splitlines()
        if line.startswith("|") and names & set(re.findall(r"`(\w+)`", line.split("|")[1]))
    ]
    assert hand_rows == []


def test_the_bugs_the_guide_names_are_the_registrys() -> None:
    """The examples in the guide's prose are bugs of the equations it names them for."""
    claims = {
        "no_terminal_mask": [
            "q_learning_update",
            "dqn_td_target",
            "double_dqn_td_target",
            "ddpg_critic_target",
            "td3_critic_target",
        ],
        "tau_swapped": ["soft_update"],
        "misplaced_square": ["dqn_loss", "critic_loss"],
    }
    text = " ".join(GUIDE.read_text("utf-8").split())
    for bug, equations in claims.items():
        assert f"`{bug}`" in text
        for name in equations:
            assert bug in {b.bug for b in get_equation(name).bugs}, (bug, name)
