"""``python -m faultwatch.cli``: the ``faultwatch`` command.

May import: :mod:`faultwatch.cli` only.
"""

from __future__ import annotations

import sys

from . import main

sys.exit(main())
