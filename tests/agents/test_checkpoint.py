"""Checkpoints: complete, resumable bit for bit, loaded without running code, refused when wrong."""

from __future__ import annotations

import pickle
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from rlverify.agents import DDPG, DQN, DDPGConfig, DQNConfig
from rlverify.agents import checkpoint as ckpt
from rlverify.errors import CheckpointError
from tests.agents.conftest import agent_state, state_equal


def _stop_at(step: int) -> Any:
    return lambda agent: agent.num_timesteps < step


@pytest.mark.slow
@pytest.mark.parametrize("stop", [250, 401])
def test_dqn_resume_equals_uninterrupted(tmp_path: Path, tiny_dqn: DQNConfig, stop: int) -> None:
    """Stop mid-run (mid-episode), save, load into a fresh process state, finish: the result is
    the uninterrupted run's, bit for bit — weights, optimiser, buffer, generators and log."""
    whole = DQN("CartPole-v1", tiny_dqn, seed=4).learn(600)
    part = DQN("CartPole-v1", tiny_dqn, seed=4).learn(600, callback=_stop_at(stop))
    assert part.num_timesteps == stop
    assert part.episode.length > 0  # the stop fell inside an episode: the env state is replayed
    part.save(tmp_path / "run.pt")
    resumed = DQN.load(tmp_path / "run.pt").learn(600)
    assert state_equal(agent_state(resumed), agent_state(whole))


@pytest.mark.slow
def test_ddpg_resume_equals_uninterrupted(tmp_path: Path, tiny_ddpg: DDPGConfig) -> None:
    """The same for DDPG, stopped inside a Pendulum episode, Ornstein–Uhlenbeck state included."""
    whole = DDPG("Pendulum-v1", tiny_ddpg, seed=2).learn(500)
    part = DDPG("Pendulum-v1", tiny_ddpg, seed=2).learn(500, callback=_stop_at(333))
    part.save(tmp_path / "run.pt")
    resumed = DDPG.load(tmp_path / "run.pt")
    assert state_equal(resumed.noise.state_dict(), part.noise.state_dict())
    resumed.learn(500)
    assert state_equal(agent_state(resumed), agent_state(whole))
    assert state_equal(resumed.noise.state_dict(), whole.noise.state_dict())


def test_request_stop_leaves_a_consistent_state(tmp_path: Path, tiny_dqn: DQNConfig) -> None:
    """request_stop (what the signal handler calls) returns between two steps."""
    agent = DQN("CartPole-v1", tiny_dqn, seed=0)

    def stop_soon(current: DQN) -> bool:
        if current.num_timesteps == 321:
            current.request_stop()
        return True

    agent.learn(600, callback=stop_soon)
    assert agent.num_timesteps == 321
    agent.save(tmp_path / "a.pt")
    assert DQN.load(tmp_path / "a.pt").num_timesteps == 321


def test_a_stop_requested_before_learn_is_kept_and_cleared_when_learn_returns(
    tiny_dqn: DQNConfig,
) -> None:
    """A signal that lands between ``rlverify train``'s start line and ``learn``'s first step asks
    for a stop before ``learn`` runs: ``learn`` honours it at once (it used to forget it and train
    the whole run), and clears it when it returns, so the next ``learn`` call trains again."""
    agent = DQN("CartPole-v1", tiny_dqn, seed=0)
    agent.request_stop()
    agent.learn(600)
    assert agent.num_timesteps == 0
    agent.learn(600)
    assert agent.num_timesteps == 600


def test_save_load_keeps_the_policy(tmp_path: Path, tiny_ddpg: DDPGConfig) -> None:
    agent = DDPG("Pendulum-v1", tiny_ddpg, seed=0).learn(300)
    agent.save(tmp_path / "p.pt")
    loaded = DDPG.load(tmp_path / "p.pt")
    observations = np.random.default_rng(0).normal(size=(10, 3)).astype(np.float32)
    np.testing.assert_array_equal(agent.predict(observations)[0], loaded.predict(observations)[0])
    assert loaded.config == agent.config
    assert loaded.evaluate(2, seed=1) == agent.evaluate(2, seed=1)


def test_fresh_agent_round_trips(tmp_path: Path, tiny_dqn: DQNConfig) -> None:
    agent = DQN("CartPole-v1", tiny_dqn, seed=3)
    agent.save(tmp_path / "fresh.pt")
    loaded = DQN.load(tmp_path / "fresh.pt")
    assert state_equal(agent_state(loaded), agent_state(agent))


def test_the_file_holds_only_plain_data(tmp_path: Path, tiny_dqn: DQNConfig) -> None:
    """The archive loads with weights_only=True and carries its format name and version."""
    DQN("CartPole-v1", tiny_dqn, seed=0).learn(200).save(tmp_path / "c.pt")
    document = torch.load(tmp_path / "c.pt", weights_only=True)
    assert document["format"] == ckpt.FORMAT
    assert document["format_version"] == ckpt.FORMAT_VERSION
    assert document["algo"] == "dqn"


class _Payload:
    """Unpickling this would create a file: the proof that code ran."""

    marker: Path

    def __reduce__(self) -> Any:
        return (Path.touch, (self.marker,))


def test_a_malicious_file_is_refused_without_running_it(tmp_path: Path) -> None:
    marker = tmp_path / "pwned"
    payload = _Payload()
    payload.marker = marker
    torch.save(
        {"format": ckpt.FORMAT, "format_version": 1, "algo": "dqn", "x": payload},
        tmp_path / "evil.pt",
    )
    with pytest.raises(CheckpointError, match="holds objects a checkpoint never contains"):
        DQN.load(tmp_path / "evil.pt")
    assert not marker.exists()


def test_truncated_file(tmp_path: Path, tiny_dqn: DQNConfig) -> None:
    DQN("CartPole-v1", tiny_dqn, seed=0).learn(200).save(tmp_path / "c.pt")
    data = (tmp_path / "c.pt").read_bytes()
    (tmp_path / "cut.pt").write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match="not a readable checkpoint"):
        DQN.load(tmp_path / "cut.pt")


@pytest.mark.parametrize(
    "content",
    [b"", b"hello, not a checkpoint", pickle.dumps({"a": 1})],
    ids=["empty", "text", "plain-pickle"],
)
def test_foreign_files(tmp_path: Path, content: bytes) -> None:
    (tmp_path / "f.pt").write_bytes(content)
    with pytest.raises(CheckpointError):
        DQN.load(tmp_path / "f.pt")


def test_a_torch_file_that_is_not_ours(tmp_path: Path) -> None:
    torch.save({"weights": torch.zeros(3)}, tmp_path / "other.pt")
    with pytest.raises(CheckpointError, match="not an rlverify agent checkpoint"):
        DQN.load(tmp_path / "other.pt")


def test_other_version_and_other_algorithm(tmp_path: Path, tiny_dqn: DQNConfig) -> None:
    DQN("CartPole-v1", tiny_dqn, seed=0).save(tmp_path / "dqn.pt")
    with pytest.raises(CheckpointError, match="is a DQN checkpoint, not a DDPG one"):
        DDPG.load(tmp_path / "dqn.pt")
    document = torch.load(tmp_path / "dqn.pt", weights_only=True)
    document["format_version"] = 99
    torch.save(document, tmp_path / "v99.pt")
    with pytest.raises(CheckpointError, match="format version 99; this rlverify reads version 1"):
        DQN.load(tmp_path / "v99.pt")


def test_mismatched_content_is_one_line(tmp_path: Path, tiny_dqn: DQNConfig) -> None:
    """A checkpoint whose weights do not fit its config: a CheckpointError, not a torch traceback."""
    DQN("CartPole-v1", tiny_dqn, seed=0).save(tmp_path / "dqn.pt")
    document = torch.load(tmp_path / "dqn.pt", weights_only=True)
    document["config"]["hidden_sizes"] = [32]
    torch.save(document, tmp_path / "bad.pt")
    with pytest.raises(
        CheckpointError, match=r"is malformed: modules.q_network.net.layers.0.weight .* shape"
    ) as info:
        DQN.load(tmp_path / "bad.pt")
    assert "\n" not in str(info.value)


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(CheckpointError, match="no checkpoint file at"):
        DQN.load(tmp_path / "nothing.pt")


def test_save_is_atomic(
    tmp_path: Path, tiny_dqn: DQNConfig, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A save that fails half-way leaves the previous checkpoint readable and no stray file."""
    agent = DQN("CartPole-v1", tiny_dqn, seed=0)
    agent.save(tmp_path / "c.pt")

    def broken(obj: Any, f: Any, *args: Any, **kwargs: Any) -> None:
        f.write(b"partial")  # into the temporary file it was given
        raise OSError("disk full")

    monkeypatch.setattr(torch, "save", broken)
    with pytest.raises(OSError, match="disk full"):
        agent.learn(200).save(tmp_path / "c.pt")
    monkeypatch.undo()
    assert DQN.load(tmp_path / "c.pt").num_timesteps == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.pt"]
    assert zipfile.is_zipfile(tmp_path / "c.pt")
