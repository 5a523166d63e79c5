"""``rlverify`` in a child process, with a hook that holds it at the moment a test waits for.

The hooks never rely on timing: each announces its moment on stdout (a save started, the env stuck,
the final evaluation begun) and holds there until the test has sent its signals and creates a flag
file; every Python signal handler the child installs says when it has run. ``sigterm-at-step:N``
holds nothing: the child sends itself SIGTERM when step N has ended.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

HOOKS = textwrap.dedent(
    """
    import sys, time
    from pathlib import Path

    hook, flag, *argv = sys.argv[1:]

    import signal
    real_signal = signal.signal
    def announcing(signum, handler):
        # Every Python handler installed says when it has run: the test waits for that line before
        # it sends the next signal (two signals sent at once may reach a handler only once, and a
        # signal sent while a handler runs may run its own handler inside that one, first).
        if not callable(handler):
            return real_signal(signum, handler)
        def announce(number, frame):
            try:
                return handler(number, frame)
            finally:
                print(f"signal {number}", flush=True)
        announce.inner = handler
        previous = real_signal(signum, announce)
        return getattr(previous, "inner", previous)
    signal.signal = announcing
    real_getsignal = signal.getsignal
    signal.getsignal = lambda signum: getattr(real_getsignal(signum), "inner", real_getsignal(signum))

    def wait(what):
        print(what, flush=True)
        deadline = time.monotonic() + 120
        while not Path(flag).exists() and time.monotonic() < deadline:
            time.sleep(0.01)

    def hold_before(owner, name, what):
        # ``owner.name`` (a function, or a method of a class) first announces ``what`` and waits.
        real = getattr(owner, name)
        def held(*args, **kwargs):
            wait(what)
            return real(*args, **kwargs)
        setattr(owner, name, held)

    if hook == "slow-save":
        import torch
        hold_before(torch, "save", "saving")
    elif hook == "slow-start":
        import gymnasium
        hold_before(gymnasium, "make", "starting")
    elif hook == "slow-evaluate":
        from rlverify.agents.base import OffPolicyAgent
        hold_before(OffPolicyAgent, "evaluate", "evaluating")
    elif hook == "signal-before-learn":
        import os
        from rlverify.agents.base import OffPolicyAgent
        real_learn = OffPolicyAgent.learn
        def learn(self, *args, **kwargs):
            # SIGTERM after the start line, before the first step: the window the CLI's handler
            # is already installed in but ``learn`` has not started.
            os.kill(os.getpid(), signal.SIGTERM)
            return real_learn(self, *args, **kwargs)
        OffPolicyAgent.learn = learn
    elif hook.startswith("sigterm-at-step:"):
        # SIGTERM sent by the child itself once the step it names has ended: the stop lands at a
        # known step, however loaded the machine is.
        import os
        from rlverify.agents import loop
        at = int(hook.partition(":")[2])
        real_take_step = loop.take_step
        def take_step(agent, env, buffer):
            real_take_step(agent, env, buffer)
            if agent.num_timesteps == at:
                os.kill(os.getpid(), signal.SIGTERM)
        loop.take_step = take_step
    elif hook == "stuck-env":
        import gymnasium
        from gymnasium.envs.classic_control.cartpole import CartPoleEnv
        calls = [0]
        class Stuck(CartPoleEnv):
            def step(self, action):
                calls[0] += 1
                if calls[0] == 300:
                    wait("stuck")
                return super().step(action)
        gymnasium.register("RlverifyStuck-v0", entry_point=Stuck, max_episode_steps=500)

    from rlverify.cli import main
    sys.exit(main(argv))
    """
)


class Child:
    """``rlverify`` in a child process with one of the hooks above."""

    def __init__(self, tmp_path: Path, hook: str, *argv: str) -> None:
        self.flag = tmp_path / "go"
        self.process = subprocess.Popen(
            [sys.executable, "-c", HOOKS, hook, str(self.flag), *argv],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            cwd=tmp_path,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )

    def wait_for(self, line: str) -> None:
        """Read the child's output up to ``line`` (it blocks there until :meth:`release`)."""
        assert self.process.stdout is not None
        for _ in range(50):
            got = self.process.stdout.readline()
            if not got:
                break
            if got.strip() == line:
                return
        self.process.kill()
        raise AssertionError(f"the child never said {line!r}: {self.process.communicate()}")

    def signal(self, *signums: int, handled: bool = True) -> None:
        """Send each signal, and (``handled``) wait until a handler in the child has run for it."""
        for signum in signums:
            self.process.send_signal(signum)
            if handled:
                self.wait_for(f"signal {signum}")

    def release(self) -> tuple[int, list[str]]:
        self.flag.write_text("go")
        _, err = self.process.communicate(timeout=300)
        return self.process.returncode, err.strip().splitlines()
