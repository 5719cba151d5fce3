"""Deprecated location, kept one release: use :mod:`faultwatch.studies.tep`.

Holds nothing of its own: every name (public or private) of
:mod:`faultwatch.studies.tep` is re-exported, and ``add_parser`` (the
``benchmark`` command, now in :mod:`faultwatch.cli.benchmark`) on first use.
May import: :mod:`faultwatch.studies.tep`; :mod:`faultwatch.cli.benchmark` lazily.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from .studies import tep as _new
from .studies.tep import *  # noqa: F403
from .studies.tep import __all__ as _study_all

if TYPE_CHECKING:  # at run time ``add_parser`` is imported on first use
    from .cli.benchmark import add_parser

__all__ = [*_study_all, "add_parser"]


def __getattr__(name: str) -> Any:
    if name == "add_parser":
        from .cli.benchmark import add_parser

        return add_parser
    return getattr(_new, name)
