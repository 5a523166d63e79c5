"""A stand-in for Ray, for the checks a sweep makes before Ray starts (no Ray needed to run them).

:func:`install` puts modules named ``ray``, ``ray.tune`` and ``ray.util`` in ``sys.modules``;
``ray.init`` records that it was called and raises :class:`RayStarted`, so a test sees what the
sweep did before it and that nothing after it ran.
"""

from __future__ import annotations

import sys
import types
from typing import Any

import pytest


class RayStarted(Exception):
    """``ray.init`` was called: the sweep got past every check it makes before Ray starts."""


def install(monkeypatch: pytest.MonkeyPatch) -> list[dict[str, Any]]:
    """Install the stand-in; returns the list each ``ray.init`` call's keywords are appended to."""
    started: list[dict[str, Any]] = []
    ray: Any = types.ModuleType("ray")
    tune: Any = types.ModuleType("ray.tune")
    util: Any = types.ModuleType("ray.util")
    ray.__version__ = "0.0+fake"
    ray.tune = tune
    ray.util = util
    util.get_node_ip_address = lambda: "127.0.0.1"
    ray.get_runtime_context = lambda: types.SimpleNamespace(get_node_id=lambda: "fake-node")
    ray.nodes = list

    def init(*args: Any, **kwargs: Any) -> None:
        started.append(kwargs)
        raise RayStarted

    ray.init = init
    ray.shutdown = lambda: None
    for name, module in (("ray", ray), ("ray.tune", tune), ("ray.util", util)):
        monkeypatch.setitem(sys.modules, name, module)
    return started


def install_script() -> str:
    """The same stand-in as Python source, for a child process; its ``ray.init`` prints
    ``ray started`` and waits for its stdin to close instead of raising."""
    return (
        "import sys, types\n"
        "ray = types.ModuleType('ray'); tune = types.ModuleType('ray.tune')\n"
        "util = types.ModuleType('ray.util')\n"
        "ray.__version__ = '0.0+fake'; ray.tune = tune; ray.util = util; ray.nodes = list\n"
        "def init(*args, **kwargs):\n"
        "    print('ray started', flush=True)\n"
        "    sys.stdin.read()\n"
        "    raise SystemExit(0)\n"
        "ray.init = init; ray.shutdown = lambda: None\n"
        "sys.modules.update({'ray': ray, 'ray.tune': tune, 'ray.util': util})\n"
    )
