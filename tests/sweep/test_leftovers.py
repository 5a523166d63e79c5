"""What a sweep driver started ends with it (:mod:`rlverify.sweep.leftovers`), without Ray: a
stand-in driver starts a helper in a session of its own, as the raylet starts Ray's agents, and is
killed with ``kill -9``."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from rlverify.sweep import leftovers

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(not Path("/proc").is_dir(), reason="Linux only: read from /proc"),
]


def _alive(pid: int) -> bool:
    return leftovers._stat(pid) is not None


def _wait_gone(pid: int, seconds: float) -> float:
    start = time.monotonic()
    while _alive(pid) and time.monotonic() - start < seconds:
        time.sleep(0.05)
    return time.monotonic() - start


DRIVER = textwrap.dedent(
    """
    import subprocess, sys, time
    from pathlib import Path
    from rlverify.sweep.leftovers import watched
    with watched(Path(sys.argv[1])) as remember:
        helper = subprocess.Popen(
            [sys.executable, "-c", "import time; time.sleep(300)", "ray::stand-in"],
            start_new_session=True,
        )
        remember()
        print(helper.pid, flush=True)
        time.sleep(300)
    """
)


def _sleeper(name: str) -> subprocess.Popen[bytes]:
    """A process that sleeps, with ``name`` on its command line (Ray's say ``ray::...``)."""
    return subprocess.Popen(
        [sys.executable, "-c", "import time; time.sleep(300)", name], start_new_session=True
    )


def test_a_helper_of_a_driver_killed_with_kill_9_is_stopped(tmp_path: Path) -> None:
    """A process the driver started in a session of its own outlives a ``kill -9`` of the driver
    (as Ray's DashboardAgent and RuntimeEnvAgent did, for more than a minute); the watchdog stops
    it within seconds."""
    driver = subprocess.Popen(
        [sys.executable, "-c", DRIVER, str(tmp_path)],
        stdout=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    helper = 0
    try:
        assert driver.stdout is not None
        helper = int(driver.stdout.readline())
        assert [e["pid"] for e in json.loads((tmp_path / leftovers.RECORD).read_text())] == [helper]
        os.killpg(driver.pid, signal.SIGKILL)
        driver.wait(timeout=10)
        assert _wait_gone(helper, 15) < 15, "the helper outlived the driver"
        deadline = time.monotonic() + 5
        while (tmp_path / leftovers.RECORD).exists() and time.monotonic() < deadline:
            time.sleep(0.05)  # the watchdog removes the record once all it lists is gone
        assert not (tmp_path / leftovers.RECORD).exists()
    finally:
        if helper and _alive(helper):
            os.kill(helper, signal.SIGKILL)
        if driver.poll() is None:
            driver.kill()
            driver.wait()
        assert driver.stdout is not None
        driver.stdout.close()


def test_a_driver_that_ends_normally_leaves_no_record_and_stops_nothing(tmp_path: Path) -> None:
    """On a normal end (Ray shut down by the driver) nothing recorded is signalled."""
    helper = _sleeper("ray::stand-in")
    try:
        with leftovers.watched(tmp_path) as remember:
            remember()  # records the helper: this process started it
            assert str(helper.pid) in (tmp_path / leftovers.RECORD).read_text()
        assert not (tmp_path / leftovers.RECORD).exists()
        time.sleep(0.5)
        assert helper.poll() is None, "a normal end stopped what it had recorded"
    finally:
        helper.kill()
        helper.wait()


def test_the_next_start_stops_what_the_record_lists_and_only_that(tmp_path: Path) -> None:
    """For a watchdog killed with its driver: the next sweep into the folder stops each listed
    process whose start time is the recorded one and whose command line is Ray's; a PID whose
    start time differs (given since to another process), or a process that is not Ray's, is left
    alone."""
    listed, reused, other = (_sleeper("ray::stand-in"), _sleeper("ray::stand-in"), _sleeper("mine"))
    try:
        start = leftovers.descendants(os.getpid())
        record = [
            {"pid": listed.pid, "start": start[listed.pid]},
            {"pid": reused.pid, "start": start[reused.pid] + 1},
            {"pid": other.pid, "start": start[other.pid]},
        ]
        (tmp_path / leftovers.RECORD).write_text(json.dumps(record))
        assert leftovers.stop_recorded(tmp_path) == [listed.pid]
        assert listed.wait(timeout=10) == -signal.SIGTERM
        assert reused.poll() is None
        assert other.poll() is None, "a record planted in the folder stopped a process not Ray's"
        assert not (tmp_path / leftovers.RECORD).exists()
    finally:
        for process in (listed, reused, other):
            if process.poll() is None:
                process.kill()
                process.wait()


def test_a_record_that_is_a_link_is_not_obeyed(tmp_path: Path) -> None:
    helper = _sleeper("ray::stand-in")
    try:
        start = leftovers.descendants(os.getpid())[helper.pid]
        (tmp_path / "elsewhere.json").write_text(json.dumps([{"pid": helper.pid, "start": start}]))
        (tmp_path / leftovers.RECORD).symlink_to(tmp_path / "elsewhere.json")
        assert leftovers.stop_recorded(tmp_path) == []
        assert helper.poll() is None
    finally:
        helper.kill()
        helper.wait()


def test_a_record_that_cannot_be_written_does_not_stop_the_sweep(tmp_path: Path) -> None:
    """A folder planted at the record's name: recording is skipped, not an error between Ray's
    start and its shutdown (which would leave Ray running)."""
    (tmp_path / leftovers.RECORD).mkdir()
    with leftovers.watched(tmp_path) as remember:
        remember()
    assert (tmp_path / leftovers.RECORD).is_dir()
