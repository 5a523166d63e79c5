"""What a sweep runs: --seeds, ALGO and ENV_IDs, and the one-line errors before any Ray starts."""

from __future__ import annotations

import sys

import pytest

from rlverify.cli import main
from rlverify.errors import ConfigError
from rlverify.sweep.plan import Plan, Trial, pairs_for, parse_seeds


@pytest.mark.parametrize(
    ("spec", "seeds"),
    [("0-4", [0, 1, 2, 3, 4]), ("0,3,7", [0, 3, 7]), ("100-102,7", [100, 101, 102, 7]), ("5", [5])],
)
def test_parse_seeds(spec: str, seeds: list[int]) -> None:
    assert parse_seeds(spec) == seeds


@pytest.mark.parametrize(
    ("spec", "match"),
    [
        ("a-b", "--seeds takes seeds like 0-9 or 0,3,7"),
        ("-1", "--seeds takes seeds like"),
        ("", "--seeds takes seeds like"),
        ("5-2", "--seeds range '5-2' runs backwards"),
        ("0-3,2", "--seeds names a seed twice"),
        (
            str(2**64),
            r"a seed must be at most 2\*\*32 - 1 = 4294967295 .* got 18446744073709551616",
        ),
        (f"0-{2**64}", r"a seed must be at most 2\*\*32 - 1"),  # was an OverflowError
        ("4294967296", r"a seed must be at most 2\*\*32 - 1"),
        ("0-200000", "--seeds names more than 100000 seeds"),
        # int() refuses strings of more than 4300 digits with a ValueError of its own
        ("1" + "0" * 5000, r"a seed must be at most .* got a 5001-digit number in '1000"),
        ("3-1" + "0" * 5000, r"got a 5001-digit number in '3-1000.*\(5003 characters\)$"),
    ],
)
def test_bad_seeds(spec: str, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        parse_seeds(spec)


def test_plan_has_one_trial_per_env_and_seed_named_like_train() -> None:
    plan = Plan(pairs=pairs_for("dqn", ["CartPole-v1", "Acrobot-v1"]), seeds=(0, 1))
    assert [t.name for t in plan.trials] == [
        "dqn-CartPole-v1-seed0",
        "dqn-CartPole-v1-seed1",
        "dqn-Acrobot-v1-seed0",
        "dqn-Acrobot-v1-seed1",
    ]
    assert Plan.from_dict(plan.to_dict()) == plan
    assert Trial("ddpg", "Pendulum-v1", 3).name == "ddpg-Pendulum-v1-seed3"


def test_presets_runs_the_four_presets() -> None:
    assert set(pairs_for("presets", [])) == {
        ("dqn", "CartPole-v1"),
        ("dqn", "Acrobot-v1"),
        ("ddpg", "Pendulum-v1"),
        ("ddpg", "MountainCarContinuous-v0"),
    }


@pytest.mark.parametrize(
    ("argv", "match"),
    [
        (["dqn", "--seeds", "0-1"], "'rlverify sweep dqn' needs at least one ENV_ID"),
        (["presets", "CartPole-v1", "--seeds", "0"], "runs the four presets and takes no ENV_ID"),
        (["dqn", "CartPole-v1", "CartPole-v1", "--seeds", "0"], "an ENV_ID is named twice"),
        (["dqn", "CartPole-v1", "--seeds", "x"], "--seeds takes seeds like 0-9 or 0,3,7"),
        (
            ["dqn", "CartPole-v1", "--seeds", "0", "--set", "nosuch=1"],
            "DQNConfig has no field 'nosuch'",
        ),
        (["dqn", "CartPole-v1", "--seeds", "0", "--steps", "0"], "--steps must be a positive"),
    ],
)
def test_sweep_user_errors_are_one_line(
    capsys: pytest.CaptureFixture[str], argv: list[str], match: str
) -> None:
    assert main(["sweep", *argv, "--out", "/nonexistent/never-made"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    assert match in err


def test_without_ray_the_sweep_says_how_to_install_it(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray raises ImportError
    assert main(["sweep", "dqn", "CartPole-v1", "--seeds", "0-1", "--out", "/nonexistent/x"]) == 2
    err = capsys.readouterr().err
    assert (
        err
        == "rlverify sweep: error: rlverify sweep needs Ray Tune: pip install 'rlverify[sweep]'\n"
    )


def test_a_sac_sweep_plans_its_runs_as_rlverify_train_sac_names_them() -> None:
    plan = Plan(pairs=pairs_for("sac", ["Pendulum-v1"]), seeds=(0, 1))
    assert [trial.name for trial in plan.trials] == [
        "sac-Pendulum-v1-seed0",
        "sac-Pendulum-v1-seed1",
    ]
    assert Plan.from_dict(plan.to_dict()) == plan
