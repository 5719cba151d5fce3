"""Deprecated location, kept one release: use :mod:`faultwatch.cli.lab`.

Holds nothing of its own: ``run_demo`` (the README's main job, ``faultwatch demo``)
is re-exported from :mod:`faultwatch.cli.lab`.
May import: :mod:`faultwatch.cli.lab` only (this shim is part of the old command
line, not of the library).
"""

from __future__ import annotations

from .cli.lab import run_demo

__all__ = ["run_demo"]
