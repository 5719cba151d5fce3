"""Benchmark data sets shipped with faultwatch.

The Tennessee Eastman process data of Russell, Chiang and Braatz are vendored
in the package (about 4 MB), so they load with no network access.

May import: its own submodule :mod:`faultwatch.datasets._tep` only.
"""

from __future__ import annotations

from . import _tep
from ._tep import (  # noqa: F401 (re-exported: __all__ below)
    TEP_FAULTS,
    TEP_N_SAMPLES,
    TEP_ONSET,
    TEP_SAMPLING_MINUTES,
    TEP_SPLITS,
    TEP_VARIABLE_DESCRIPTIONS,
    TEP_VARIABLES,
    load_tep,
    tep_fault_mask,
)

__all__ = list(_tep.__all__)  # the names imported above
