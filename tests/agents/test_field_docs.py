"""The one-line field descriptions that ``rlverify presets`` prints are whole first sentences."""

from __future__ import annotations

import pytest

pytest.importorskip("torch")

from rlverify.agents import DDPGConfig, DQNConfig
from rlverify.agents.overrides import field_docs

pytestmark = pytest.mark.needs_torch


@pytest.mark.parametrize("config", [DQNConfig, DDPGConfig], ids=["dqn", "ddpg"])
def test_every_description_is_a_whole_sentence(config: type[DQNConfig] | type[DDPGConfig]) -> None:
    """A field's description is its docstring's first sentence: never cut at an ellipsis or an
    abbreviation inside it, so it never ends on a comma or an open parenthesis."""
    docs = field_docs(config)
    assert docs, "no field descriptions found"
    for name, text in docs.items():
        assert text and text == text.strip(), (name, text)
        assert not text.endswith((",", "(", "...")), (name, text)
        assert text.count("(") == text.count(")"), (name, text)


def test_the_keep_best_description_reaches_the_end_of_its_sentence() -> None:
    text = field_docs(DQNConfig)["keep_best_every"]
    assert text.endswith("the optimisers keep their state"), text
