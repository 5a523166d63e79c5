"""docs/adapters.md and the context section of docs/verify-your-update.md: every Python block on
the guide is Python, and the step the update page shows with the kit's noise installed passes,
while the same step drawing its own noise is caught."""

from __future__ import annotations

import ast
import re
from pathlib import Path
from typing import Any

import pytest

DOCS = Path(__file__).resolve().parents[2] / "docs"


def _blocks(page: str) -> list[str]:
    text = (DOCS / page).read_text("utf-8")
    blocks: list[str] = re.findall(r"^```python\n(.*?)^```$", text, re.M | re.S)
    return blocks


def test_the_guide_lists_every_library_and_its_blocks_are_python() -> None:
    text = (DOCS / "adapters.md").read_text("utf-8")
    for library in ("Stable-Baselines3", "Tianshou", "TorchRL", "CleanRL"):
        assert f"\n## {library}\n" in text
    blocks = _blocks("adapters.md")
    assert len(blocks) >= 6
    for block in blocks:
        ast.parse(block)


def _context_step() -> str:
    found = [b for b in _blocks("verify-your-update.md") if "context.noise.install()" in b]
    assert len(found) == 1
    return found[0].replace('check_update("td3", td3_drawing)', "")


@pytest.mark.needs_torch
def test_the_td3_step_with_the_noise_installed_passes_and_without_it_is_caught() -> None:
    pytest.importorskip("torch")
    from rlverify.testing import UpdateMismatch, check_update

    code = _context_step()
    namespace: dict[str, Any] = {}
    exec(code, namespace)
    check_update("td3", namespace["td3_drawing"], max_examples=10)

    own: dict[str, Any] = {}
    exec(code.replace("with context.noise.install():", "if True:"), own)
    with pytest.raises(UpdateMismatch):
        check_update("td3", own["td3_drawing"], max_examples=10)
