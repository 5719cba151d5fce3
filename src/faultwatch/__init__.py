"""faultwatch: fault detection for electromechanical and process-control systems.

Learn a model of normal operation, watch new data for faults with the thesis'
fixed and adaptive thresholds, and find the variable to blame.

The package is imported lazily (PEP 562): ``import faultwatch`` loads only
:mod:`faultwatch.exceptions`; ``from faultwatch import PCAMonitor`` (or any name
of ``__all__``) imports the module that defines it on first use, and
``faultwatch.<submodule>`` imports that submodule. This keeps the command line
(``faultwatch --version``) fast. Layers: docs/architecture.md.

May import: :mod:`faultwatch.exceptions` at import time; the modules named in
``_LAZY`` (core kernels and detectors) on first attribute access. It never
imports ``faultwatch.cli`` or ``faultwatch.studies`` by itself.
"""

from __future__ import annotations

__version__ = "0.1.0"

import importlib
from typing import Any

from .exceptions import DataError as DataError
from .exceptions import FaultwatchError as FaultwatchError
from .exceptions import FaultwatchWarning as FaultwatchWarning
from .exceptions import ModelFileError as ModelFileError
from .exceptions import NotFittedError as NotFittedError

#: public name -> the submodule that defines it (imported on first use).
_LAZY: dict[str, str] = {
    # the detector protocol and registry
    "Detector": "_base",
    "Result": "_base",
    "detector_class": "_base",
    "detector_methods": "_base",
    "register_detector": "_base",
    # detectors
    "PCAMonitor": "monitor",
    "DynamicPCAMonitor": "dynamic",
    "CVAMonitor": "cva",
    "CalibratedCVAMonitor": "cva",
    "CVAMEWMAMonitor": "cva_mewma",
    "KalmanMonitor": "kalman",
    "DriftAwareMonitor": "drift",
    "ResidualMonitor": "residual",
    # streaming, pre-processing, files
    "OnlineMonitor": "streaming",
    "WaveletDenoiser": "wavelets",
    "CausalWaveletDenoiser": "wavelets",
    "load_model": "io",
    "read_table": "io",
    "save_model": "io",
    # kernels
    "adaptive_z": "stats",
    "hotelling_t2": "stats",
    "spe": "stats",
    "spe_limit": "stats",
    "t2_limit": "stats",
    "ThresholdResult": "thresholds",
    "WindowState": "thresholds",
    "time_varying_threshold": "thresholds",
    # the carried state of a PCA stream
    "MonitorState": "monitor",
}

__all__ = sorted(
    [
        "DataError",
        "FaultwatchError",
        "FaultwatchWarning",
        "ModelFileError",
        "NotFittedError",
        "__version__",
        *_LAZY,
    ]
)


def __getattr__(name: str) -> Any:
    module_name = _LAZY.get(name)
    if module_name is not None:
        value = getattr(importlib.import_module(f".{module_name}", __name__), name)
        globals()[name] = value  # later look-ups skip this hook
        return value
    if not name.startswith("__"):
        try:  # faultwatch.<submodule> without importing it first
            return importlib.import_module(f".{name}", __name__)
        except ModuleNotFoundError as exc:
            if exc.name != f"{__name__}.{name}":
                raise
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
