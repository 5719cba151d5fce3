"""Deprecated location, kept one release: use :mod:`faultwatch.cli.lab`.

Holds nothing of its own: ``parse_fault`` and ``add_parser`` (``simulate``,
``experiment``, ``demo``) are re-exported from :mod:`faultwatch.cli.lab`.
May import: :mod:`faultwatch.cli.lab` only (this shim is part of the old command
line, not of the library).
"""

from __future__ import annotations

from .cli.lab import add_parser, parse_fault

__all__ = ["add_parser", "parse_fault"]
