"""Configs and presets: typed, documented field by field, and checked when built."""

from __future__ import annotations

import ast
import dataclasses
import inspect
import itertools
import textwrap
from typing import Any

import pytest

from rlverify.agents import (
    DDPG_PRESETS,
    DQN_PRESETS,
    DDPGConfig,
    DQNConfig,
    ddpg_config,
    dqn_config,
)
from rlverify.agents.config import config_from_dict, config_to_dict, replace_config
from rlverify.agents.presets import THRESHOLDS
from rlverify.errors import ConfigError


@pytest.mark.parametrize("cls", [DQNConfig, DDPGConfig])
def test_every_field_has_a_docstring(cls: type[Any]) -> None:
    """Each field is followed by its own string literal, the attribute docstring Sphinx renders, in
    the class or in the shared base that declares it (and where a class gives a shared field
    another default, there too)."""
    documented = set()
    for owner in [c for c in cls.__mro__ if dataclasses.is_dataclass(c)]:
        tree = ast.parse(textwrap.dedent(inspect.getsource(owner)))
        body = tree.body[0].body  # type: ignore[attr-defined]
        declared = set()
        for node, following in itertools.pairwise([*body, None]):
            if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
                declared.add(node.target.id)
                if (
                    isinstance(following, ast.Expr)
                    and isinstance(following.value, ast.Constant)
                    and isinstance(following.value.value, str)
                    and following.value.value.strip()
                ):
                    documented.add(node.target.id)
        if owner is cls:
            assert declared <= documented, (
                f"undocumented in {cls.__name__}: {declared - documented}"
            )
    assert documented == {field.name for field in dataclasses.fields(cls)}


@pytest.mark.parametrize(
    ("cls", "field", "value", "match"),
    [
        (DQNConfig, "gamma", 1.5, r"DQNConfig.gamma must be <= 1.0, got 1.5"),
        (DQNConfig, "learning_rate", 0.0, r"DQNConfig.learning_rate must be > 0.0, got 0.0"),
        (DQNConfig, "batch_size", 0, r"DQNConfig.batch_size must be >= 1, got 0"),
        (DQNConfig, "train_freq", 2.5, r"DQNConfig.train_freq must be an integer, got 2.5"),
        (DQNConfig, "tau", 0.0, r"DQNConfig.tau must be > 0"),
        (DQNConfig, "exploration_final_eps", -0.1, r"exploration_final_eps must be >= 0.0"),
        (DQNConfig, "hidden_sizes", (64, 0), r"hidden_sizes must hold positive integers"),
        (DQNConfig, "hidden_sizes", [64], r"hidden_sizes must be a non-empty tuple"),
        (DQNConfig, "loss", "l1", r"DQNConfig.loss must be one of mse, huber; got 'l1'"),
        (DQNConfig, "max_grad_norm", -1.0, r"max_grad_norm must be > 0.0"),
        (DQNConfig, "double_q", 1, r"double_q must be a bool"),
        (DQNConfig, "learning_rate", float("nan"), r"learning_rate must be finite"),
        (DDPGConfig, "tau", 2.0, r"DDPGConfig.tau must be <= 1.0, got 2.0"),
        (DDPGConfig, "noise", "pink", r"DDPGConfig.noise must be one of gaussian, ou, none"),
        (DDPGConfig, "noise_sigma", -0.5, r"noise_sigma must be >= 0.0"),
        (DDPGConfig, "buffer_size", 10, r"batch_size \(256\) must not exceed buffer_size \(10\)"),
        (DDPGConfig, "learning_starts", -1, r"learning_starts must be >= 0, got -1"),
        (DQNConfig, "hidden_precision", "float16", r"hidden_precision must be one of float32, bf"),
        (DDPGConfig, "hidden_precision", "bf16", r"DDPGConfig.hidden_precision .*got 'bf16'"),
    ],
)
def test_bad_values_name_the_field_and_value(
    cls: type[Any], field: str, value: object, match: str
) -> None:
    with pytest.raises(ConfigError, match=match):
        cls(**{field: value})


def test_presets_cover_the_four_handout_envs() -> None:
    assert set(DQN_PRESETS) == {"CartPole-v1", "Acrobot-v1"}
    assert set(DDPG_PRESETS) == {"Pendulum-v1", "MountainCarContinuous-v0"}
    assert set(THRESHOLDS) == {
        *(("dqn", env) for env in DQN_PRESETS),
        *(("ddpg", env) for env in DDPG_PRESETS),
    }


def test_other_envs_get_the_defaults() -> None:
    assert dqn_config("LunarLander-v3") == DQNConfig()
    assert ddpg_config(None) == DDPGConfig()
    assert dqn_config("CartPole-v1") is DQN_PRESETS["CartPole-v1"]


@pytest.mark.parametrize(
    "config", [*DQN_PRESETS.values(), *DDPG_PRESETS.values(), DQNConfig(), DDPGConfig()]
)
def test_dict_round_trip(config: DQNConfig | DDPGConfig) -> None:
    """A config survives the JSON-able form the checkpoint and summary.json store."""
    values = config_to_dict(config)
    assert all(not isinstance(v, tuple) for v in values.values())
    assert config_from_dict(type(config), values) == config  # type: ignore[type-var]


def test_unknown_fields_are_refused() -> None:
    with pytest.raises(ConfigError, match=r"DQNConfig has no field.* learning_rat"):
        replace_config(DQNConfig(), learning_rat=1e-3)
    with pytest.raises(ConfigError, match=r"DDPGConfig has no field.* colour"):
        config_from_dict(DDPGConfig, {"colour": "red"})
    assert replace_config(DQNConfig(), gamma=0.9).gamma == 0.9
