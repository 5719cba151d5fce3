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


def test_frame_to_array_of_numeric_columns_equals_the_column_wise_conversion():
    """The all-numeric fast path gives what converting each column gives."""
    import numpy as np
    import pandas as pd

    from faultwatch._validation import frame_to_array

    frame = pd.DataFrame(
        {
            "a": [1.5, np.nan, -2.0],
            "b": [1, 2, 3],
            "c": [True, False, True],
            "d": pd.array([1, None, 3], dtype="Int64"),
        }
    )
    expected = frame.apply(pd.to_numeric, errors="coerce").to_numpy(
        dtype=np.float64, na_value=np.nan
    )
    np.testing.assert_array_equal(frame_to_array(frame), expected)
