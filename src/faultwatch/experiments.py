"""Deprecated location, kept one release: use :mod:`faultwatch.studies.thesis`.

Holds nothing of its own: every name (public or private) of
:mod:`faultwatch.studies.thesis` is re-exported.
May import: :mod:`faultwatch.studies.thesis` only.
"""

from __future__ import annotations

from typing import Any

from .studies import thesis as _new
from .studies.thesis import *  # noqa: F403
from .studies.thesis import __all__  # noqa: F401


def __getattr__(name: str) -> Any:
    return getattr(_new, name)
