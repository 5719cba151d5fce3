"""Deprecated location, kept one release: use :mod:`faultwatch.studies.suite`.

Holds nothing of its own: every name (public or private) of
:mod:`faultwatch.studies.suite` is re-exported.
May import: :mod:`faultwatch.studies.suite` only.
"""

from __future__ import annotations

from typing import Any

from .studies import suite as _new
from .studies.suite import *  # noqa: F403
from .studies.suite import __all__  # noqa: F401


def __getattr__(name: str) -> Any:
    return getattr(_new, name)
