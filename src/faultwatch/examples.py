"""A small built-in example process, for the quick start and the CLI's tests.

Four correlated variables driven by two latent factors (a feed rate and a
temperature), sampled every second, with an optional sensor bias fault.

May import: NumPy and pandas; no faultwatch module.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

__all__ = ["example_process"]


def example_process(
    n_samples: int = 2000,
    *,
    fault_start: int | None = None,
    fault_size: float = 1.5,
    fault_variable: str = "outlet_temperature",
    seed: int = 0,
) -> pd.DataFrame:
    """Simulate the example process.

    Parameters
    ----------
    n_samples : int
        Number of samples (1 s apart).
    fault_start : int, optional
        Sample from which a bias of ``fault_size`` (in units of that sensor's
        standard deviation) is added to ``fault_variable``; no fault if None.
    fault_size : float
        Bias in standard deviations of the variable.
    fault_variable : str
        Which sensor is biased.
    seed : int
        Random seed.

    Returns
    -------
    DataFrame
        Columns ``time, feed_flow, pump_power, inlet_temperature,
        outlet_temperature``.
    """
    rng = np.random.default_rng(seed)
    # slowly varying latent factors (AR(1))
    latent = np.zeros((n_samples, 2))
    shocks = rng.normal(size=(n_samples, 2))
    for i in range(1, n_samples):
        latent[i] = 0.98 * latent[i - 1] + 0.2 * shocks[i]
    feed, temperature = latent[:, 0], latent[:, 1]
    noise = rng.normal(scale=0.05, size=(n_samples, 4))
    frame = pd.DataFrame(
        {
            "time": np.arange(n_samples, dtype=np.float64),
            "feed_flow": 10.0 + 1.0 * feed + noise[:, 0],
            "pump_power": 3.0 + 0.3 * feed + noise[:, 1] * 0.3,
            "inlet_temperature": 60.0 + 2.0 * temperature + noise[:, 2] * 2,
            "outlet_temperature": 75.0
            + 2.0 * temperature
            - 1.0 * feed
            + noise[:, 3] * 2,
        }
    )
    if fault_start is not None:
        if fault_variable not in frame.columns or fault_variable == "time":
            raise ValueError(f"Unknown fault_variable {fault_variable!r}.")
        std = frame[fault_variable].std()
        frame.loc[fault_start:, fault_variable] += fault_size * std
    return frame
