"""Ray in the tests stays on this machine: every node on the loopback interface.

``RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0`` makes Ray take 127.0.0.1 as each node's address (it is read
when Ray is first imported, so it is set here, before any test imports it). Each test that starts
Ray shuts it down again, also when it fails.
"""

from __future__ import annotations

import os

os.environ["RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"] = "0"
os.environ.setdefault("RAY_AIR_NEW_OUTPUT", "0")
