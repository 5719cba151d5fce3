"""The public API: ``faultwatch.__all__`` is exactly what users are promised."""

from __future__ import annotations

import inspect

import pytest

import faultwatch
from faultwatch._base import Detector, detector_methods

PUBLIC = {
    # errors
    "DataError",
    "FaultwatchError",
    "FaultwatchWarning",
    "ModelFileError",
    "NotFittedError",
    "__version__",
    # the protocol
    "Detector",
    "Result",
    "detector_class",
    "detector_methods",
    "register_detector",
    # detectors
    "PCAMonitor",
    "DynamicPCAMonitor",
    "CVAMonitor",
    "CalibratedCVAMonitor",
    "CVAMEWMAMonitor",
    "DriftAwareMonitor",
    "KalmanMonitor",
    "ResidualMonitor",
    # streaming, pre-processing, files
    "OnlineMonitor",
    "WaveletDenoiser",
    "CausalWaveletDenoiser",
    "load_model",
    "read_table",
    "save_model",
    # kernels
    "adaptive_z",
    "hotelling_t2",
    "spe",
    "spe_limit",
    "t2_limit",
    "ThresholdResult",
    "WindowState",
    "time_varying_threshold",
    # the carried state of a PCA stream
    "MonitorState",
}


def test_all_is_the_promised_public_api():
    assert set(faultwatch.__all__) == PUBLIC
    assert list(faultwatch.__all__) == sorted(faultwatch.__all__)


@pytest.mark.parametrize("name", sorted(PUBLIC - {"__version__"}))
def test_every_public_name_resolves_and_is_documented(name):
    value = getattr(faultwatch, name)
    assert inspect.getdoc(value), f"{name} has no docstring"


def test_every_registered_detector_is_exported():
    exported = {
        getattr(faultwatch, n) for n in faultwatch.__all__ if n != "__version__"
    }
    for cls in detector_methods().values():
        if cls.__module__.startswith("faultwatch."):
            assert cls in exported, cls.__name__
            assert issubclass(cls, Detector)
