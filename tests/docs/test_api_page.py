"""The API page's class entries: what autodoc is asked to document for each exported class."""

from __future__ import annotations

import pytest

pytest.importorskip("sphinx")
pytest.importorskip("torch")

from rlverify_docs.api import api_lines


def _options(module: str, name: str) -> list[str]:
    lines = api_lines(module)
    start = lines.index(f".. autoclass:: {module}.{name}")
    end = lines.index("", start)
    return lines[start + 1 : end]


@pytest.mark.parametrize("name", ["DQN", "DDPG"])
def test_agents_document_what_they_inherit_from_their_private_base(name: str) -> None:
    """learn, predict, evaluate, save and load live on the undocumented OffPolicyAgent."""
    assert "   :inherited-members: ABC, Generic, object" in _options("rlverify.agents", name)


@pytest.mark.parametrize("name", ["DQNConfig", "DDPGConfig"])
def test_configs_document_the_fields_of_their_private_base(name: str) -> None:
    """The fields both configs share are declared once, on the undocumented OffPolicyConfig."""
    assert "   :inherited-members: object" in _options("rlverify.agents", name)


@pytest.mark.parametrize("name", ["GaussianNoise", "ReplayBuffer"])
def test_classes_with_documented_or_foreign_bases_do_not(name: str) -> None:
    # GaussianNoise's base, ActionNoise, is on the page itself; ReplayBuffer has no rlverify base.
    assert not any("inherited-members" in line for line in _options("rlverify.agents", name))


def test_the_reference_documents_real_parameter_types() -> None:
    """autodoc renders each parameter's annotation: the NumPy reference's are array-likes,
    floats, generators and callables, never ``Any``."""
    import inspect
    import typing

    import rlverify.reference as reference

    untyped = [
        f"{name}({parameter})"
        for name in reference.__all__
        if inspect.isfunction(function := getattr(reference, name))
        for parameter, hint in typing.get_type_hints(function).items()
        if hint is typing.Any
    ]
    assert not untyped, f"annotated Any: {', '.join(untyped)}"
