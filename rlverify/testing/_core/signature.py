"""Signatures checked before values: does a user's function take the arguments of its contract?

A function whose parameters have other names, or come in another order, fails a value check in a
way that says nothing about the cause (a crash about shapes, or values from swapped arguments).
:func:`signature_mismatch` compares the function's parameters with the contract's first and, when
they differ, says so in one sentence and writes the adapter that maps one onto the other.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

__all__ = ["SignatureMismatch", "signature_mismatch"]

SYNONYMS: dict[str, tuple[str, ...]] = {
    "reward": ("rewards", "r", "rew", "reward_batch"),
    "terminated": ("dones", "done", "terminals", "terminal", "d", "is_terminal", "terminations"),
    "next_q_values": ("next_q", "q_next", "next_qs", "target_q", "next_q_target", "q_target"),
    "next_q_online": ("next_q_online_values", "online_next_q", "q_next_online"),
    "next_q_target": ("target_next_q", "q_next_target"),
    "q_values": ("q", "qs", "q_pred", "predicted_q", "current_q"),
    "action": ("actions", "a", "act"),
    "target": ("targets", "y", "td_target", "td_targets", "target_params", "tgt"),
    "next_state": ("next_states", "next_obs", "next_observations", "s_next", "obs_next"),
    "states": ("state", "obs", "observations", "s"),
    "state": ("states", "obs", "observation", "s"),
    "gamma": ("discount", "discount_factor", "g"),
    "tau": ("polyak", "rho", "t"),
    "target_actor": ("actor_target", "target_policy", "actor_tgt"),
    "target_critic": ("critic_target", "target_q_network", "critic_tgt"),
    "online": ("source", "params", "online_params", "src", "local"),
    "q_network": ("q_net", "qnet", "net", "model", "policy_net", "online_network", "q_func"),
    "target_network": ("target_net", "q_net_target", "target_model", "target_q_net", "tgt_net"),
    "optimizer": ("optim", "opt", "optimiser"),
    "batch": ("samples", "replay_data", "data", "transitions", "minibatch"),
    "actor_optimizer": ("actor_optim", "actor_opt", "policy_optimizer", "pi_optimizer"),
    "critic_optimizer": ("critic_optim", "critic_opt", "q_optimizer"),
    "actor": ("policy", "pi", "actor_net"),
    "critic": ("q_function", "qf", "critic_net", "q"),
    "actor_target": ("target_actor", "actor_tgt", "pi_targ", "target_policy"),
    "critic_target": ("target_critic", "critic_tgt", "q_targ", "target_q"),
}
"""Names the contract's parameters often go by in other code."""


@dataclass(frozen=True)
class SignatureMismatch:
    """The function's parameters, the contract's, and the adapter between them."""

    function: str
    theirs: tuple[str, ...]
    contract: str
    adapter: str
    reason: str

    def message(self) -> str:
        return (
            f"your function takes ({', '.join(self.theirs)}); the contract is {self.contract}: "
            f"{self.reason}. An adapter:\n{self.adapter}"
        )


def _rendered(parameter: inspect.Parameter) -> str:
    if parameter.kind is inspect.Parameter.VAR_POSITIONAL:
        return "*" + parameter.name
    if parameter.kind is inspect.Parameter.VAR_KEYWORD:
        return "**" + parameter.name
    return parameter.name


def contract_text(positional: Sequence[str], keyword: Sequence[str]) -> str:
    inner = ", ".join([*positional, *(["*", *keyword] if keyword else [])])
    return f"({inner})"


def _match(theirs: Sequence[str], ours: Sequence[str]) -> dict[str, str]:
    """Their parameter → our argument: same name, then a known synonym, then what is left in order."""
    mapping: dict[str, str] = {}
    left = list(ours)
    for name in theirs:
        if name in left:
            mapping[name] = name
            left.remove(name)
    for name in theirs:
        if name in mapping:
            continue
        for candidate in left:
            if name.lower() in SYNONYMS.get(candidate, ()):
                mapping[name] = candidate
                left.remove(candidate)
                break
    for name in theirs:
        if name not in mapping and left:
            mapping[name] = left.pop(0)
    return mapping


def signature_mismatch(
    function: Callable[..., Any],
    positional: Sequence[str],
    keyword: Sequence[str],
    *,
    adapter_name: str = "adapter",
    optional: Sequence[str] = (),
) -> SignatureMismatch | None:
    """``None`` if ``function`` takes ``positional`` arguments in that order (by position) and
    ``keyword`` ones by name, with no other required parameter; otherwise what differs.
    ``optional`` keywords are passed only to a function that names them (a step's ``context``),
    so one it names is bound with the others.

    Positional parameters are compared by name too: a function whose first two parameters are the
    contract's second and first (``(terminated, reward, …)``) would be called with them swapped."""
    try:
        signature = inspect.signature(function)
    except (TypeError, ValueError):  # a builtin or a C function: nothing to compare
        return None
    parameters = list(signature.parameters.values())
    plain = [
        p
        for p in parameters
        if p.kind in (inspect.Parameter.POSITIONAL_ONLY, inspect.Parameter.POSITIONAL_OR_KEYWORD)
    ]
    theirs = tuple(_rendered(p) for p in parameters)
    name = getattr(function, "__name__", type(function).__name__)
    contract = contract_text(positional, keyword)
    reason: str | None = None
    named = [k for k in optional if k in signature.parameters and k not in keyword]
    try:
        signature.bind(*[None] * len(positional), **dict.fromkeys([*keyword, *named]))
    except TypeError as error:
        reason = str(error)
    if reason is None:
        names = [p.name for p in plain[: len(positional)]]
        known = set(positional) | set(keyword)
        for ours, their in zip(positional, names):
            if their != ours and (their in known or _canonical(their, known) not in (None, ours)):
                reason = (
                    f"its parameter {their!r} is in the place of the contract's {ours!r}, so it "
                    f"would receive {ours}"
                )
                break
    if reason is None:
        return None
    mapping = _match(
        [p.name for p in parameters if p.kind not in _VARIADIC and p.name not in named],
        [*positional, *keyword],
    )
    mapping |= {k: k for k in named}
    call = []
    for p in parameters:
        if p.kind in _VARIADIC:
            continue
        argument = mapping.get(p.name)
        if argument is None:
            continue
        keyword_only = p.kind is inspect.Parameter.KEYWORD_ONLY
        call.append(f"{p.name}={argument}" if keyword_only else argument)
    after = [*keyword, *named]
    signature_line = ", ".join([*positional, *(["*", *after] if after else [])])
    adapter = f"    def {adapter_name}({signature_line}):\n        return {name}({', '.join(call)})"
    return SignatureMismatch(name, theirs, contract, adapter, reason)


_VARIADIC = (inspect.Parameter.VAR_POSITIONAL, inspect.Parameter.VAR_KEYWORD)


def _canonical(name: str, known: set[str]) -> str | None:
    """The contract argument a parameter name stands for, if the synonym table says so uniquely."""
    matches = [k for k in known if name.lower() in SYNONYMS.get(k, ())]
    return matches[0] if len(matches) == 1 else None
