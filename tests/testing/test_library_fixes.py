"""A named bug's fix in the checked library's own terms (issue 22, item 4): ``check_update`` and
``check_storage`` take ``library=``, the adapters declare theirs, and a bug whose record carries a
fix for that library gives it instead of the general one."""

from __future__ import annotations

import pytest

torch = pytest.importorskip("torch")

from rlverify.errors import ConfigError  # noqa: E402
from rlverify.registry.steps.common import (  # noqa: E402
    LIBRARIES,
    STEP_CONTRACT_BUGS,
    StepBug,
    StepContractBug,
    library_key,
)
from rlverify.registry.steps.hypotheses import STEP_BUGS, library_fix  # noqa: E402
from rlverify.testing import (  # noqa: E402
    ScriptedEnv,
    StorageMismatch,
    UpdateMismatch,
    check_storage,
    check_update,
)
from rlverify.testing.adapters import StepAdapter  # noqa: E402
from tests.testing import step_catalogue  # noqa: E402
from tests.testing.test_storage import collect, stores_done  # noqa: E402

pytestmark = pytest.mark.needs_torch

TRUNCATION_BUG = step_catalogue.dqn_done_is_terminated_or_truncated


def _fix(library: str | None) -> str:
    with pytest.raises(UpdateMismatch) as caught:
        check_update("dqn", TRUNCATION_BUG, max_examples=30, shrink=False, library=library)
    (first, *_) = caught.value.diagnosis
    assert first.bug == "truncation_as_terminal", str(caught.value)
    assert f"fix: {first.fix}" in str(caught.value)
    return first.fix


def test_the_truncation_bug_is_fixed_in_each_librarys_terms() -> None:
    general = _fix(None)
    assert "terminated flag alone" in general
    assert "handle_timeout_termination=True" in _fix("stable-baselines3")
    assert "rb.add(obs, real_next_obs, actions, rewards, terminations, infos)" in _fix("cleanrl")
    assert _fix("tianshou") == general  # no Tianshou-specific fix: the general one


def test_an_adapter_declares_its_library_and_an_override_wins() -> None:
    adapter = StepAdapter("stable-baselines3 2.9.2 (DQN)", "dqn", TRUNCATION_BUG)
    with pytest.raises(UpdateMismatch) as caught:
        adapter.check(max_examples=30, shrink=False)
    assert "handle_timeout_termination=True" in caught.value.diagnosis[0].fix
    with pytest.raises(UpdateMismatch) as general:
        adapter.check(max_examples=30, shrink=False, library=None)
    assert "handle_timeout_termination" not in general.value.diagnosis[0].fix


def test_storage_rows_are_fixed_in_the_librarys_terms() -> None:
    env = ScriptedEnv()
    batch = collect(env, stores_done)
    with pytest.raises(StorageMismatch) as general:
        check_storage(env, batch)
    with pytest.raises(StorageMismatch) as sb3:
        check_storage(env, batch, library="stable-baselines3 2.9.2")
    assert general.value.bugs == sb3.value.bugs == ("truncation_stored_as_terminal",)
    assert "handle_timeout_termination" not in str(general.value)
    assert "fix: keep the replay buffer's handle_timeout_termination=True" in str(sb3.value)


@pytest.mark.parametrize("library", ["keras", "", 3])
def test_an_unknown_library_is_refused_naming_the_argument_and_the_value(library: object) -> None:
    with pytest.raises(ConfigError, match=rf"library must be one of .* got {library!r}"):
        check_update("dqn", TRUNCATION_BUG, library=library)  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match=rf"library must be one of .* got {library!r}"):
        check_storage(ScriptedEnv(), collect(ScriptedEnv()), library=library)  # type: ignore[arg-type]


def test_library_names_read_as_the_adapters_write_them() -> None:
    assert library_key("stable-baselines3 2.9.2 (DDPG)") == "stable-baselines3"
    assert library_key("CleanRL (written out)") == "cleanrl"
    assert library_key("tianshou 2.1.0") == "tianshou"
    assert library_key("TorchRL") == "torchrl"
    assert library_key("") is None
    assert library_key("sb3") is None


def test_every_library_fix_names_a_known_library_and_differs_from_the_general_fix() -> None:
    records: list[StepBug | StepContractBug] = [*STEP_BUGS, *STEP_CONTRACT_BUGS.values()]
    with_fixes = [record for record in records if record.fixes]
    assert {r.bug for r in with_fixes} >= {
        "truncation_as_terminal",
        "policy_delay_miscounted",
        "target_action_not_clipped",
    }
    for record in with_fixes:
        assert set(record.fixes) <= set(LIBRARIES), record.bug
        for library, fix in record.fixes.items():
            assert fix != record.fix
            assert library_fix(record.bug, library) == fix
