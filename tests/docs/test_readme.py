"""The README and the docs' front page, as a new user reads them: the test command CI runs, the
sections a user looks for, links that lead somewhere, and a package whose metadata holds no
address that is not one."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
README = (ROOT / "README.md").read_text("utf-8")


def _sections(text: str) -> dict[str, str]:
    parts = re.split(r"^## (.+)$", text, flags=re.MULTILINE)
    return {title.strip(): body for title, body in zip(parts[1::2], parts[2::2])}


def _commands(body: str) -> list[list[str]]:
    """Each command of the section's ```bash blocks, split into words, comments left out."""
    blocks = re.findall(r"^```bash\n(.*?)^```$", body, flags=re.MULTILINE | re.DOTALL)
    return [
        shlex.split(line, comments=True)
        for block in blocks
        for line in block.splitlines()
        if line.strip() and not line.lstrip().startswith("#")
    ]


def test_the_readme_test_command_is_what_ci_runs() -> None:
    """.ci/run runs the README's test command, ``nox`` with no arguments, as its first stage."""
    [command] = _commands(_sections(README)["Tests"])
    assert command[command.index("&&") + 1 :] == ["nox"]
    ci = (ROOT / ".ci" / "run").read_text("utf-8")
    # The first line that runs nox names the README's command and passes nox no argument (it may
    # run beside another stage, in a `together` group).
    [first] = [line for line in ci.splitlines() if '"$nox' in line][:1]
    assert re.fullmatch(r'\s*(stage )?"README test command: nox" "\$nox"( \\)?', first), first


@pytest.mark.parametrize(
    ("section", "command", "link"),
    [
        ("Quick start", ["rlverify", "verify"], None),
        ("Verify your function", ["rlverify", "check"], "docs/verify-your-own.md"),
        ("Verify your whole update step", None, "docs/verify-your-update.md"),
        ("Train", ["rlverify", "train"], "docs/presets.md"),
        ("Many seeds", ["rlverify", "sweep"], "docs/many-seeds.md"),
        ("Use the equations", None, "docs/conventions.md"),
    ],
)
def test_each_user_section_has_its_command_and_its_link(
    section: str, command: list[str] | None, link: str | None
) -> None:
    body = _sections(README)[section]
    if command is not None:
        assert any(words[: len(command)] == command for words in _commands(body))
    if link is not None:
        assert f"]({link})" in body


def test_the_update_step_section_shows_check_update() -> None:
    body = _sections(README)["Verify your whole update step"]
    assert "from rlverify.testing import check_update" in body
    assert 'check_update("dqn", my_update)' in body


def test_the_equations_snippet_sets_one_thread() -> None:
    body = _sections(README)["Use the equations"]
    assert "torch.set_num_threads(1)" in body


def test_every_relative_link_in_the_readme_leads_to_a_file() -> None:
    links = re.findall(r"\]\(([^)#]+)\)", README)
    assert links, "the README links nothing"
    missing = [link for link in links if "://" not in link and not (ROOT / link).exists()]
    assert missing == []


def test_a_dependency_group_install_says_which_pip_it_needs() -> None:
    for path in ("README.md", "CONTRIBUTING.md"):
        for line in (ROOT / path).read_text("utf-8").splitlines():
            if "--group" in line and "pip install" in line:
                assert "pip 25.1" in line, f"{path}: {line.strip()}"


def test_the_readme_leaves_maintainer_detail_to_contributing() -> None:
    for detail in ("RLVERIFY_MATRIX_TORCH_NEXT", "RLVERIFY_TORCH", ".ci/run", "AMD EPYC"):
        assert detail not in README, detail
    assert "RLVERIFY_MATRIX_TORCH_NEXT" in (ROOT / "CONTRIBUTING.md").read_text("utf-8")


def test_the_front_page_links_both_verify_pages_and_the_conformance_table() -> None:
    front = (ROOT / "docs" / "index.md").read_text("utf-8")
    for page in ("verify-your-own", "verify-your-update", "conformance", "presets"):
        assert f"{{doc}}`{page}`" in front, page


def test_the_package_metadata_gives_only_real_addresses() -> None:
    tomllib = pytest.importorskip("tomllib")  # Python >= 3.11
    with (ROOT / "pyproject.toml").open("rb") as file:
        urls = tomllib.load(file)["project"].get("urls", {})
    assert [url for url in urls.values() if not url.startswith("https://")] == []
