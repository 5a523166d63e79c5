"""``python -m rlverify``: the same as the ``rlverify`` command."""

import sys

from rlverify.cli import main

sys.exit(main())
