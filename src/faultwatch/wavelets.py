"""Wavelet de-noising of process measurements (thesis section 3.3.2.2).

Two transformers are provided:

* :class:`WaveletDenoiser` -- the offline (batch) de-noiser the thesis applies
  before PCA monitoring in section 5.2.2: decompose every variable with the
  discrete wavelet transform, threshold the detail coefficients, reconstruct
  (eq. 3.35). It is **non-causal**: it uses the whole record.
* :class:`CausalWaveletDenoiser` -- an online variant on a moving dyadic
  window (Nounou & Bakshi, 1999): the output at sample ``t`` uses samples
  ``<= t`` only, and a series can be fed in chunks of any size with the state
  carried between calls.

Both follow the scikit-learn transformer conventions (``fit`` / ``transform``
/ ``fit_transform`` / ``get_params`` / ``set_params``) without depending on
scikit-learn, and both serialise to JSON-able dictionaries.

May import: NumPy, pandas, PyWavelets, :mod:`faultwatch._base`,
:mod:`faultwatch._validation`, :mod:`faultwatch.exceptions`.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pandas as pd
import pywt

from ._base import ParamsMixin
from ._validation import check_array, check_int, check_is_fitted
from .exceptions import DataError, ModelFileError

__all__ = [
    "CausalWaveletDenoiser",
    "WaveletDenoiser",
    "estimate_noise_sigma",
    "min_samples_for_level",
]

#: Median absolute value of a standard normal variable (Donoho & Johnstone).
_MAD_NORMAL = 0.6745

_THRESHOLD_MODES = ("soft", "hard")
_THRESHOLD_RULES = ("universal", "bayes")
_FORMAT_VERSION = 1


# ---------------------------------------------------------------------------
# small helpers shared by both transformers
# ---------------------------------------------------------------------------


def _check_wavelet(wavelet: object) -> pywt.Wavelet:
    if not isinstance(wavelet, str):
        raise TypeError(
            f"wavelet must be the name of a discrete wavelet (a str such as 'db4'); "
            f"got {type(wavelet).__name__}."
        )
    if wavelet not in pywt.wavelist(kind="discrete"):
        raise DataError(
            f"wavelet={wavelet!r} is not a discrete wavelet known to PyWavelets. "
            "The available names can be obtained by running: "
            "print(pywt.wavelist(kind='discrete'))"
        )
    return pywt.Wavelet(wavelet)


def _check_level(level: object) -> int:
    return check_int(level, "level", 1)


def _check_choice(value: object, name: str, options: tuple[str, ...]) -> str:
    if not isinstance(value, str) or value not in options:
        raise DataError(f"{name} must be one of {list(options)}; got {value!r}.")
    return value


def _check_extension(value: object) -> str:
    return _check_choice(value, "signal_extension", tuple(pywt.Modes.modes))


def min_samples_for_level(wavelet: str, level: int) -> int:
    """Return the fewest samples a ``level``-deep decomposition accepts.

    PyWavelets' :func:`pywt.dwt_max_level` allows level ``L`` for ``n`` samples
    when ``n >= (filter_length - 1) * 2**L``: the approximation at the deepest
    level is then still longer than the filter (thesis section 3.3.2.1).

    Parameters
    ----------
    wavelet : str
        Name of a discrete wavelet, e.g. ``"db4"`` (filter length 8).
    level : int
        Decomposition depth, at least 1.

    Returns
    -------
    int
        The minimum number of samples, e.g. 112 for ``"db4"`` at level 4.

    Raises
    ------
    DataError
        If the wavelet is unknown or the level is below 1.
    """
    filter_length = _check_wavelet(wavelet).dec_len
    return (filter_length - 1) * 2 ** _check_level(level)


def _check_length(n: int, wavelet: pywt.Wavelet, level: int, what: str) -> None:
    minimum = (wavelet.dec_len - 1) * 2**level
    if n < minimum:
        max_level = pywt.dwt_max_level(n, wavelet.dec_len)
        if max_level >= 1:
            hint = f"use level <= {max_level} for {n} samples"
        else:
            hint = "use a shorter wavelet (e.g. 'haar') or a longer record"
        raise DataError(
            f"{what} has {n} sample(s), but a level-{level} decomposition with "
            f"{wavelet.name!r} needs at least {minimum} "
            f"((filter length {wavelet.dec_len} - 1) * 2**{level}); {hint}."
        )


def _rounding_level(wavelet: pywt.Wavelet) -> float:
    """Relative size of the detail coefficients of a constant signal.

    They would be 0 if the high-pass filter summed to 0 exactly; in floating
    point (and for PyWavelets' tabulated filters, e.g. sym5 to ~3e-12) they
    are ``c * sum(dec_hi)``. A sigma below this level times the column's
    largest magnitude is rounding error, not noise.
    """
    high = np.asarray(wavelet.dec_hi, dtype=np.float64)
    return 4.0 * (abs(float(high.sum())) + high.size * np.finfo(np.float64).eps)


def _mad_sigma(
    detail: np.ndarray, values: np.ndarray, wavelet: pywt.Wavelet
) -> np.ndarray:
    """Robust noise sigma per column: median(|d|) / 0.6745 (0 if only rounding)."""
    sigma = np.median(np.abs(detail), axis=0) / _MAD_NORMAL
    scale = np.max(np.abs(values), axis=0) if values.shape[0] else 0.0
    return np.where(sigma <= _rounding_level(wavelet) * scale, 0.0, sigma)


def estimate_noise_sigma(
    X: object, *, wavelet: str = "db4", signal_extension: str = "symmetric"
) -> np.ndarray:
    """Estimate the white-noise standard deviation of each variable.

    The estimate is the median absolute value of the finest-scale detail
    coefficients divided by 0.6745 (Donoho & Johnstone, 1994): at the finest
    scale a smooth signal contributes little, so the coefficients are mostly
    noise, and the median makes the estimate robust to the few large
    coefficients a step or a fault produces.

    Parameters
    ----------
    X : array-like of shape (n_samples, n_features)
        The measurements; a pandas DataFrame is accepted.
    wavelet : str, default "db4"
        Discrete wavelet used for the one-level decomposition.
    signal_extension : str, default "symmetric"
        PyWavelets signal-extension mode (see ``pywt.Modes.modes``).

    Returns
    -------
    ndarray of shape (n_features,)
        Estimated noise sigma per variable. A flat-lined variable gives
        exactly 0 (a sigma at the filter's rounding level counts as 0), never
        NaN.

    Raises
    ------
    DataError
        If ``X`` is not a finite 2-D array with at least 2 samples, or a
        parameter is invalid.

    References
    ----------
    D. L. Donoho and I. M. Johnstone, "Ideal spatial adaptation by wavelet
    shrinkage", Biometrika 81(3), 425-455, 1994.
    """
    wave = _check_wavelet(wavelet)
    extension = _check_extension(signal_extension)
    values = check_array(X, min_samples=2)
    _, detail = pywt.dwt(values, wave, mode=extension, axis=0)
    return _mad_sigma(detail, values, wave)


def _row_median(values: np.ndarray) -> np.ndarray:
    """Median of each row via ``np.partition`` (cheaper than ``np.median``)."""
    n = values.shape[1]
    half = n // 2
    if n % 2:
        return np.partition(values, half, axis=1)[:, half]
    part = np.partition(values, (half - 1, half), axis=1)
    return 0.5 * (part[:, half - 1] + part[:, half])


def _apply_threshold(coeffs: np.ndarray, value: np.ndarray, mode: str) -> np.ndarray:
    """``pywt.threshold`` with an array threshold, safe where the threshold is 0.

    ``pywt.threshold(0.0, 0.0, "soft")`` is NaN (0/0); a zero threshold means
    "keep the coefficient", so those entries are passed through unchanged.
    """
    value = np.asarray(value, dtype=np.float64)
    positive = value > 0
    safe = np.where(positive, value, 1.0)
    with np.errstate(over="ignore"):  # |c| tiny: value/|c| overflows to inf, clipped
        shrunk = pywt.threshold(coeffs, safe, mode=mode)
    return np.where(positive, shrunk, coeffs)


def _universal_factor(n: int) -> float:
    """sqrt(2 ln n), the VisuShrink multiplier of sigma."""
    return math.sqrt(2.0 * math.log(n)) if n > 1 else 0.0


def _bayes_threshold(detail: np.ndarray, sigma: np.ndarray) -> np.ndarray:
    """BayesShrink threshold per column for one detail sub-band.

    ``lambda = sigma**2 / sigma_x`` with ``sigma_x = sqrt(max(mean(d**2) -
    sigma**2, 0))`` (Chang, Yu & Vetterli, 2000). If the sub-band holds no
    signal energy (``sigma_x = 0``) every coefficient is treated as noise and
    the threshold is infinite (the sub-band is removed); a zero sigma gives a
    zero threshold.
    """
    variance = np.mean(detail**2, axis=0)
    noise_var = sigma**2
    signal_sd = np.sqrt(np.maximum(variance - noise_var, 0.0))
    has_signal = signal_sd > 0
    ratio = noise_var / np.where(has_signal, signal_sd, 1.0)
    threshold = np.where(has_signal, ratio, np.inf)
    return np.where(sigma > 0, threshold, 0.0)


class _Wrapper:
    """Turn a result array back into the caller's container (ndarray or DataFrame)."""

    def __init__(self, X: object) -> None:
        self._frame = X if isinstance(X, pd.DataFrame) else None

    def __call__(self, values: np.ndarray) -> np.ndarray | pd.DataFrame:
        if self._frame is None:
            return values
        return pd.DataFrame(
            values, index=self._frame.index, columns=self._frame.columns
        )


class _ParamsMixin(ParamsMixin):
    """The shared parameter protocol plus input checks of the de-noisers."""

    def fit_transform(self, X: object, y: object = None) -> np.ndarray | pd.DataFrame:
        """Fit to ``X`` and return ``transform(X)`` (de-noised training data).

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            Training measurements.
        y : None
            Ignored.

        Returns
        -------
        ndarray or DataFrame of shape (n_samples, n_features)
        """
        return self.fit(X).transform(X)

    def is_fitted(self) -> bool:
        """True once :meth:`fit` has set the noise levels (``sigma_``)."""
        return "sigma_" in vars(self)

    def _fit_sigma(
        self, values: np.ndarray, wave: pywt.Wavelet, extension: str
    ) -> None:
        """Set ``sigma_`` (MAD of the finest details) and ``noise_free_``."""
        _, detail = pywt.dwt(values, wave, mode=extension, axis=0)
        self.sigma_ = _mad_sigma(detail, values, wave)
        self.noise_free_ = self.sigma_ == 0

    def _base_dict(self) -> dict[str, Any]:
        """``{"class", "format_version", "params", "fitted"}`` of :meth:`to_dict`."""
        fitted = None
        if self.is_fitted():
            fitted = {
                "sigma": [float(s) for s in self.sigma_],
                "feature_names": self.feature_names_in_,
            }
        return {
            "class": type(self).__name__,
            "format_version": _FORMAT_VERSION,
            "params": self.get_params(),
            "fitted": fitted,
        }

    @classmethod
    def _rebuild(cls, data: object) -> tuple[Any, dict[str, Any]]:
        """A de-noiser with the parameters and fitted values of ``data``."""
        checked = _check_model_dict(data, cls)
        try:
            obj = cls(**checked["params"])
        except TypeError as exc:
            raise ModelFileError(
                f"{cls.__name__} params are invalid ({exc})."
            ) from None
        obj._validated()
        _restore_fitted(obj, checked["fitted"])
        return obj, checked

    def _check_X(self, X: object, *, reset: bool, min_samples: int = 1) -> np.ndarray:
        names = [str(c) for c in X.columns] if isinstance(X, pd.DataFrame) else None
        if reset:
            values = check_array(X, feature_names=names, min_samples=min_samples)
            self.n_features_in_ = values.shape[1]
            self.feature_names_in_ = names
            return values
        expected = self.feature_names_in_
        if names is not None and expected is not None and names != expected:
            raise DataError(
                f"X has columns {names}, but {type(self).__name__} was fitted on "
                f"columns {expected}. Select and order the columns as in training."
            )
        return check_array(
            X,
            n_features=self.n_features_in_,
            feature_names=names or expected,
            min_samples=min_samples,
        )


def _check_model_dict(data: object, cls: type) -> dict[str, Any]:
    if not isinstance(data, dict) or data.get("class") != cls.__name__:
        found = data.get("class") if isinstance(data, dict) else type(data).__name__
        raise ModelFileError(
            f"expected a dict written by {cls.__name__}.to_dict(); got {found!r}."
        )
    if data.get("format_version") != _FORMAT_VERSION:
        raise ModelFileError(
            f"{cls.__name__} dict has format_version {data.get('format_version')!r}; "
            f"this faultwatch reads version {_FORMAT_VERSION}."
        )
    for key in ("params", "fitted"):
        if key not in data:
            raise ModelFileError(f"{cls.__name__} dict has no {key!r} entry.")
    return data


def _restore_fitted(obj: _ParamsMixin, fitted: dict[str, Any] | None) -> None:
    if fitted is None:
        return
    try:
        sigma = np.asarray(fitted["sigma"], dtype=np.float64)
        names = fitted.get("feature_names")
    except (KeyError, TypeError, ValueError) as exc:
        raise ModelFileError(f"fitted entry is malformed ({exc}).") from None
    if sigma.ndim != 1 or not np.isfinite(sigma).all() or (sigma < 0).any():
        raise ModelFileError(
            "fitted 'sigma' must be a list of finite, non-negative numbers."
        )
    if names is not None and len(names) != sigma.size:
        raise ModelFileError(
            f"fitted entry lists {len(names)} feature names for {sigma.size} sigmas."
        )
    obj.sigma_ = sigma
    obj.n_features_in_ = int(sigma.size)
    obj.feature_names_in_ = None if names is None else [str(n) for n in names]
    obj.noise_free_ = sigma == 0


# ---------------------------------------------------------------------------
# offline (non-causal) de-noiser
# ---------------------------------------------------------------------------


class WaveletDenoiser(_ParamsMixin):
    """Offline wavelet de-noising of each variable (thesis section 3.3.2.2).

    The three steps of the thesis' de-noising procedure are applied column by
    column: (1) decompose with the discrete wavelet transform
    (``pywt.wavedec``), (2) threshold the detail coefficients
    (``pywt.threshold``; the approximation coefficients are kept), (3)
    reconstruct, ``f_hat = W^{-1} Gamma_hat`` (eq. 3.35, ``pywt.waverec``),
    trimmed to the input length. The defaults are the settings of thesis
    section 5.2.2: Daubechies-4 wavelet, four levels, soft thresholding.

    .. warning::
       This transformer is **non-causal**. The decomposition covers the whole
       record, so the value returned for sample ``t`` depends on samples after
       ``t``; changing a future sample changes earlier outputs. It suits
       recorded data (training, post-mortem analysis). For on-line monitoring
       use :class:`CausalWaveletDenoiser`.

    Parameters
    ----------
    wavelet : str, default "db4"
        Name of a discrete wavelet (``pywt.wavelist(kind='discrete')``).
    level : int, default 4
        Decomposition depth. A record needs at least
        ``(filter_length - 1) * 2**level`` samples (112 for db4, level 4);
        see :func:`min_samples_for_level`.
    mode : {"soft", "hard"}, default "soft"
        Thresholding: ``hard`` zeroes coefficients with ``|c| < lambda``;
        ``soft`` also shrinks the others towards zero by ``lambda``.
    threshold_rule : {"universal", "bayes"}, default "universal"
        ``universal`` (VisuShrink): ``lambda = sigma * sqrt(2 ln n)`` with ``n``
        the length of the record being transformed, one threshold for all
        levels. ``bayes`` (BayesShrink): a threshold per level,
        ``sigma**2 / sigma_x`` with ``sigma_x**2 = max(mean(d**2) - sigma**2,
        0)`` from that level's coefficients; if a level carries no signal
        energy all its coefficients are removed.
    sigma_source : {"fit", "record"}, default "fit"
        Where the noise sigma comes from. ``fit``: estimated per variable
        from the training data and reused, so new records are de-noised with
        the same noise level (a fault that raises the noise does not raise
        the threshold). ``record``: re-estimated from each record passed to
        ``transform``.
    signal_extension : str, default "symmetric"
        PyWavelets signal-extension mode at the record boundaries
        (``pywt.Modes.modes``).

    Attributes
    ----------
    sigma_ : ndarray of shape (n_features,)
        Noise sigma per variable from the training data: median absolute
        value of the finest detail coefficients / 0.6745
        (:func:`estimate_noise_sigma`).
    noise_free_ : ndarray of shape (n_features,), dtype bool
        Variables whose estimated sigma is 0 (a flat-lined sensor, or a
        signal without noise at the finest scale).
    n_features_in_ : int
        Number of variables seen in ``fit``.
    feature_names_in_ : list of str or None
        Column names when ``fit`` was given a DataFrame.

    Notes
    -----
    *What ``fit`` learns.* Only ``sigma_`` (and the number and names of the
    variables). With ``sigma_source="record"`` ``sigma_`` is still stored but
    not used.

    *Flat-lined variables.* When the median absolute finest detail
    coefficient is 0 (a constant column, or a piecewise-constant one such as
    a coarsely quantised or on/off signal whose detail coefficients mostly
    vanish) the noise sigma is 0 -- a sigma at the rounding level of the
    filter (``4 * (|sum(dec_hi)| + len(dec_hi) * eps)`` times the column's
    largest magnitude) counts as 0 -- so the
    threshold is 0 and the variable is returned unchanged (perfect
    reconstruction), never NaN. Such variables are listed in ``noise_free_``.
    The MAD is not replaced by another spread estimate: a sensor that is
    flat in training should be looked at, not silently smoothed.

    References
    ----------
    D. L. Donoho and I. M. Johnstone, "Ideal spatial adaptation by wavelet
    shrinkage", Biometrika 81(3), 425-455, 1994.

    S. G. Chang, B. Yu and M. Vetterli, "Adaptive wavelet thresholding for
    image denoising and compression", IEEE Trans. Image Processing 9(9),
    1532-1546, 2000.

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> t = np.linspace(0, 1, 1024)
    >>> clean = np.sin(2 * np.pi * 3 * t)[:, None]
    >>> noisy = clean + 0.2 * rng.standard_normal(clean.shape)
    >>> denoised = WaveletDenoiser().fit_transform(noisy)
    >>> bool(np.std(denoised - clean) < 0.5 * np.std(noisy - clean))
    True
    """

    def __init__(
        self,
        *,
        wavelet: str = "db4",
        level: int = 4,
        mode: str = "soft",
        threshold_rule: str = "universal",
        sigma_source: str = "fit",
        signal_extension: str = "symmetric",
    ) -> None:
        self.wavelet = wavelet
        self.level = level
        self.mode = mode
        self.threshold_rule = threshold_rule
        self.sigma_source = sigma_source
        self.signal_extension = signal_extension

    def _validated(self) -> tuple[pywt.Wavelet, int, str, str, str, str]:
        return (
            _check_wavelet(self.wavelet),
            _check_level(self.level),
            _check_choice(self.mode, "mode", _THRESHOLD_MODES),
            _check_choice(self.threshold_rule, "threshold_rule", _THRESHOLD_RULES),
            _check_choice(self.sigma_source, "sigma_source", ("fit", "record")),
            _check_extension(self.signal_extension),
        )

    def fit(self, X: object, y: object = None) -> WaveletDenoiser:
        """Estimate the noise sigma of every variable from training data.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            Training measurements (ndarray or DataFrame), finite.
        y : None
            Ignored; present for pipeline compatibility.

        Returns
        -------
        self

        Raises
        ------
        DataError
            If ``X`` has NaN/inf, is not 2-D, is shorter than the level
            allows, or a parameter is invalid.
        """
        wave, level, _, _, _, extension = self._validated()
        values = self._check_X(X, reset=True)
        _check_length(values.shape[0], wave, level, "X")
        self._fit_sigma(values, wave, extension)
        return self

    def transform(self, X: object) -> np.ndarray | pd.DataFrame:
        """De-noise a record (non-causal: uses the whole record).

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            Measurements with the training variables.

        Returns
        -------
        ndarray or DataFrame of shape (n_samples, n_features)
            De-noised record; a DataFrame keeps the index and columns.

        Raises
        ------
        NotFittedError
            If ``fit`` has not been called.
        DataError
            If ``X`` has NaN/inf, the wrong variables, or too few samples.
        """
        check_is_fitted(self, "sigma_")
        wave, level, mode, rule, source, extension = self._validated()
        values = self._check_X(X, reset=False)
        n = values.shape[0]
        _check_length(n, wave, level, "X")
        coeffs = pywt.wavedec(values, wave, mode=extension, level=level, axis=0)
        if source == "fit":
            sigma = self.sigma_
        else:
            sigma = _mad_sigma(coeffs[-1], values, wave)
        new_coeffs = [coeffs[0]]
        for detail in coeffs[1:]:
            if rule == "universal":
                value = sigma * _universal_factor(n)
            else:
                value = _bayes_threshold(detail, sigma)
            new_coeffs.append(_apply_threshold(detail, value, mode))
        result = pywt.waverec(new_coeffs, wave, mode=extension, axis=0)[:n]
        return _Wrapper(X)(np.ascontiguousarray(result))

    def to_dict(self) -> dict[str, Any]:
        """Return a JSON-able dict of the parameters and fitted sigmas.

        Returns
        -------
        dict
            ``{"class", "format_version", "params", "fitted"}``; ``fitted``
            is None for an unfitted transformer.
        """
        return self._base_dict()

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> WaveletDenoiser:
        """Rebuild a transformer written by :meth:`to_dict`.

        Parameters
        ----------
        data : dict
            Output of :meth:`to_dict` (e.g. after a JSON round trip).

        Returns
        -------
        WaveletDenoiser

        Raises
        ------
        ModelFileError
            If ``data`` is not such a dict or is corrupt.
        """
        obj, data = cls._rebuild(data)
        return obj


# ---------------------------------------------------------------------------
# causal (moving-window) de-noiser
# ---------------------------------------------------------------------------


def _is_power_of_two(n: int) -> bool:
    return n >= 1 and n & (n - 1) == 0


def _window_operators(
    wavelet: pywt.Wavelet, level: int, window: int, extension: str
) -> dict[str, np.ndarray]:
    """Linear operators that give the last de-noised sample of a window.

    The DWT of a window ``w`` is linear, ``c = A w``, and so is the inverse,
    so the last reconstructed sample is ``g . c_hat`` for a fixed row vector
    ``g``. Only coefficients with ``g != 0`` matter (those whose synthesis
    functions touch the last sample), and of those only the window samples
    with a non-zero analysis weight: ``support`` most recent samples.
    """
    eye = np.eye(window)
    coeffs = pywt.wavedec(eye, wavelet, mode=extension, level=level, axis=0)
    sizes = [c.shape[0] for c in coeffs]
    total = sum(sizes)
    # Synthesis: reconstruct from each unit coefficient at once.
    units = []
    offset = 0
    for size in sizes:
        block = np.zeros((size, total))
        block[:, offset : offset + size] = np.eye(size)
        units.append(block)
        offset += size
    synthesis = pywt.waverec(units, wavelet, mode=extension, axis=0)[window - 1]
    analysis = np.concatenate(coeffs, axis=0)  # (total, window)
    is_detail = np.repeat(np.arange(len(sizes)) > 0, sizes)
    keep = synthesis != 0
    analysis = analysis[keep]
    used = np.flatnonzero(np.any(analysis != 0, axis=0))
    first = int(used[0]) if used.size else window - 1
    return {
        "analysis": np.ascontiguousarray(analysis[:, first:].T),  # (support, m)
        "synthesis": synthesis[keep],  # (m,)
        "is_detail": is_detail[keep],  # (m,)
        "finest": np.ascontiguousarray(coeffs[-1].T),  # (window, n_finest)
    }


class CausalWaveletDenoiser(_ParamsMixin):
    """Causal wavelet de-noising on a moving dyadic window (on-line capable).

    For every sample ``t`` the most recent ``window`` samples
    ``x[t - window + 1 .. t]`` are decomposed, thresholded and reconstructed
    exactly as :class:`WaveletDenoiser` would do for that window alone, and
    the **last** sample of the de-noised window is the output at ``t``
    (on-line multiscale filtering, Nounou & Bakshi, 1999). The output at
    ``t`` therefore depends on samples ``<= t`` only.

    Parameters
    ----------
    wavelet : str, default "db4"
        Name of a discrete wavelet (``pywt.wavelist(kind='discrete')``).
    level : int, default 4
        Decomposition depth.
    window : int or None, default None
        Window length, a power of two with at least
        ``(filter_length - 1) * 2**level`` samples (:func:`min_samples_for_level`).
        None picks the smallest such power of two: 128 for db4 at level 4.
    mode : {"soft", "hard"}, default "soft"
        Thresholding of the detail coefficients.
    sigma_source : {"fit", "window"}, default "fit"
        ``fit``: noise sigma per variable from the training data (the same
        universal threshold ``sigma * sqrt(2 ln window)`` for every window).
        ``window``: re-estimated in every window from its finest detail
        coefficients (median / 0.6745); this follows slow changes of the
        noise level but costs more.
    signal_extension : str, default "symmetric"
        PyWavelets extension mode at the window edges.

    Attributes
    ----------
    sigma_ : ndarray of shape (n_features,)
        Noise sigma per variable from the training data.
    noise_free_ : ndarray of shape (n_features,), dtype bool
        Variables with ``sigma_ == 0`` (passed through unchanged when
        ``sigma_source="fit"``).
    window_ : int
        The window length in use.
    n_warmup_ : int
        ``window_ - 1``: the number of initial samples returned raw.
    support_ : int
        With ``sigma_source="fit"`` the output at ``t`` depends only on the
        ``support_`` most recent samples (``<= window_``).
    n_features_in_ : int
        Number of variables seen in ``fit``.
    feature_names_in_ : list of str or None
        Column names when ``fit`` was given a DataFrame.

    Notes
    -----
    *Warm-up.* Until ``window`` samples have been seen there is no full
    window; the first ``window - 1`` samples of a stream (after ``fit``,
    :meth:`reset`, or with a fresh state) are returned **unchanged** (raw),
    never NaN. ``state_dict()["n_seen"]`` and ``n_warmup_`` tell which outputs
    are raw.

    *Streaming.* :meth:`transform` treats its input as a complete series
    starting from an empty state and does not touch the stream state.
    :meth:`update` continues the stream kept in the object;
    :meth:`transform_chunk` is the same without hidden state (the state is
    passed in and returned). Feeding a series in chunks of any size gives the
    same output as one :meth:`transform` call. The state (the last
    ``window - 1`` samples and a counter) is a JSON-able dict.

    *Parameters* changed with ``set_params`` take effect at the next ``fit``.

    *Cost.* The DWT and its inverse are linear, so the last reconstructed
    sample of a window is ``g . T(A w)``, where ``T`` is the thresholding.
    Only the coefficients whose synthesis functions reach the last sample
    enter (31 of 154 for db4, level 4, window 128), each a fixed linear
    combination of the ``support_`` most recent samples (106). The
    transformer therefore evaluates one small matrix product per block of
    samples, vectorised over samples and variables, instead of a full
    decomposition per sample.

    References
    ----------
    M. N. Nounou and B. R. Bakshi, "On-line multiscale filtering of random
    and gross errors without process models", AIChE Journal 45(5),
    1041-1058, 1999.

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(1)
    >>> train = rng.standard_normal((500, 2))
    >>> den = CausalWaveletDenoiser().fit(train)
    >>> x = rng.standard_normal((300, 2))
    >>> whole = den.transform(x)
    >>> parts = np.vstack([den.update(x[:17]), den.update(x[17:])])
    >>> bool(np.allclose(whole, parts, rtol=0, atol=1e-12))
    True
    """

    _BLOCK_ROWS = 2048  # (samples x variables) per matrix product (cache-sized)

    def __init__(
        self,
        *,
        wavelet: str = "db4",
        level: int = 4,
        window: int | None = None,
        mode: str = "soft",
        sigma_source: str = "fit",
        signal_extension: str = "symmetric",
    ) -> None:
        self.wavelet = wavelet
        self.level = level
        self.window = window
        self.mode = mode
        self.sigma_source = sigma_source
        self.signal_extension = signal_extension

    # -- parameters ------------------------------------------------------------

    def _validated(self) -> tuple[pywt.Wavelet, int, int, str, str, str]:
        wave = _check_wavelet(self.wavelet)
        level = _check_level(self.level)
        mode = _check_choice(self.mode, "mode", _THRESHOLD_MODES)
        source = _check_choice(self.sigma_source, "sigma_source", ("fit", "window"))
        extension = _check_extension(self.signal_extension)
        minimum = (wave.dec_len - 1) * 2**level
        window = self.window
        if window is None:
            window = 1 << max(minimum - 1, 1).bit_length()
        else:
            if isinstance(window, bool) or not isinstance(window, int | np.integer):
                raise TypeError(f"window must be an int; got {type(window).__name__}.")
            window = int(window)
            if not _is_power_of_two(window) or window < minimum:
                smallest = 1 << max(minimum - 1, 1).bit_length()
                raise DataError(
                    f"window must be a power of two with at least {minimum} "
                    f"samples for {wave.name!r} at level {level}; got {window}. "
                    f"Use window={smallest} (or larger), or a lower level."
                )
        return wave, level, window, mode, source, extension

    def _build(self) -> None:
        wave, level, window, mode, source, extension = self._validated()
        self._mode, self._source = mode, source  # as validated at fit time
        self.window_ = window
        self.n_warmup_ = window - 1
        self._ops = _window_operators(wave, level, window, extension)
        self._rounding = _rounding_level(wave)
        self.support_ = int(self._ops["analysis"].shape[0])

    # -- fitting ---------------------------------------------------------------

    def fit(self, X: object, y: object = None) -> CausalWaveletDenoiser:
        """Estimate the noise sigma per variable and reset the stream state.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            Training measurements, at least ``window`` samples.
        y : None
            Ignored.

        Returns
        -------
        self

        Raises
        ------
        DataError
            If ``X`` has NaN/inf, fewer than ``window`` samples, or a
            parameter is invalid.
        """
        wave, _, window, _, _, extension = self._validated()
        values = self._check_X(X, reset=True)
        if values.shape[0] < window:
            raise DataError(
                f"X has {values.shape[0]} sample(s); CausalWaveletDenoiser needs at "
                f"least window={window} training samples. Give more training data "
                "or a smaller window/level."
            )
        self._fit_sigma(values, wave, extension)
        self._build()
        self.reset()
        return self

    # -- the kernel --------------------------------------------------------------

    def _outputs(self, full: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """De-noised last sample of the windows ending at ``full[rows]``."""
        ops = self._ops
        window = self.window_
        n_features = full.shape[1]
        analysis, synthesis, is_detail = (
            ops["analysis"],
            ops["synthesis"],
            ops["is_detail"],
        )
        support = analysis.shape[0]
        factor = _universal_factor(window)
        out = np.empty((rows.size, n_features))
        if rows.size == 0:
            return out
        span = support if self._source == "fit" else window
        # views[j] = full[j : j + span].T, shape (n_features, span)
        views = np.lib.stride_tricks.sliding_window_view(full, span, axis=0)
        starts = rows - span + 1
        block = max(1, self._BLOCK_ROWS // n_features)
        for lo in range(0, rows.size, block):
            idx = starts[lo : lo + block]
            chunk = views[idx[0] : idx[-1] + 1]  # rows are consecutive
            flat = np.ascontiguousarray(chunk).reshape(-1, span)
            if self._source == "fit":
                coeffs = flat @ analysis  # (b * p, m)
                sigma = np.tile(self.sigma_, idx.size)[:, None]
            else:
                coeffs = flat[:, span - support :] @ analysis
                finest = np.abs(flat @ ops["finest"])  # (b * p, n_finest)
                sigma = _row_median(finest) / _MAD_NORMAL
                scale = np.max(np.abs(flat), axis=1)
                rounding = sigma <= self._rounding * scale
                sigma = np.where(rounding, 0.0, sigma)[:, None]
            value = np.where(is_detail, sigma * factor, 0.0)
            shrunk = _apply_threshold(coeffs, value, self._mode)
            out[lo : lo + idx.size] = (shrunk @ synthesis).reshape(idx.size, n_features)
        return out

    def _run(
        self, values: np.ndarray, buffer: np.ndarray, n_seen: int
    ) -> tuple[np.ndarray, np.ndarray, int]:
        window = self.window_
        full = np.concatenate([buffer, values], axis=0)
        n_new = values.shape[0]
        out = values.copy()
        first_warm = max(0, window - 1 - n_seen)
        rows = np.arange(first_warm, n_new) + buffer.shape[0]
        if rows.size:
            out[first_warm:] = self._outputs(full, rows)
        keep = min(window - 1, full.shape[0])
        new_buffer = full[full.shape[0] - keep :].copy()
        return out, new_buffer, n_seen + n_new

    # -- public streaming API ------------------------------------------------------

    def transform(self, X: object) -> np.ndarray | pd.DataFrame:
        """De-noise a whole series causally, starting from an empty state.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            Measurements with the training variables.

        Returns
        -------
        ndarray or DataFrame of shape (n_samples, n_features)
            Output at ``t`` uses samples ``<= t`` only; the first
            ``n_warmup_`` samples are returned raw.

        Raises
        ------
        NotFittedError
            If ``fit`` has not been called.
        DataError
            If ``X`` has NaN/inf or the wrong variables.
        """
        check_is_fitted(self, "sigma_")
        values = self._check_X(X, reset=False)
        empty = np.empty((0, values.shape[1]))
        out, _, _ = self._run(values, empty, 0)
        return _Wrapper(X)(out)

    def reset(self) -> CausalWaveletDenoiser:
        """Forget the stream: the next :meth:`update` starts a new warm-up.

        Returns
        -------
        self
        """
        check_is_fitted(self, "sigma_")
        self._buffer = np.empty((0, self.n_features_in_))
        self._n_seen = 0
        return self

    def update(self, chunk: object) -> np.ndarray | pd.DataFrame:
        """De-noise the next chunk of a stream, carrying the state in the object.

        Parameters
        ----------
        chunk : array-like of shape (n_chunk, n_features)
            The next samples of the stream (any number of rows, also 0).

        Returns
        -------
        ndarray or DataFrame of shape (n_chunk, n_features)

        Raises
        ------
        NotFittedError, DataError
            As for :meth:`transform`.
        """
        check_is_fitted(self, "sigma_")
        values = self._check_X(chunk, reset=False, min_samples=0)
        out, self._buffer, self._n_seen = self._run(values, self._buffer, self._n_seen)
        return _Wrapper(chunk)(out)

    def transform_chunk(
        self, chunk: object, state: dict[str, Any] | None = None
    ) -> tuple[np.ndarray | pd.DataFrame, dict[str, Any]]:
        """De-noise a chunk with an explicit state; the object is not changed.

        Parameters
        ----------
        chunk : array-like of shape (n_chunk, n_features)
            The next samples.
        state : dict or None
            A state returned by a previous call or by :meth:`state_dict`;
            None starts a new stream.

        Returns
        -------
        out : ndarray or DataFrame of shape (n_chunk, n_features)
        state : dict
            JSON-able state to pass with the following chunk.

        Raises
        ------
        NotFittedError, DataError
            As for :meth:`transform`, or if ``state`` does not fit this model.
        """
        check_is_fitted(self, "sigma_")
        values = self._check_X(chunk, reset=False, min_samples=0)
        if state is None:
            buffer, n_seen = np.empty((0, values.shape[1])), 0
        else:
            buffer, n_seen = self._parse_state(state)
        out, buffer, n_seen = self._run(values, buffer, n_seen)
        return _Wrapper(chunk)(out), self._state_from(buffer, n_seen)

    def _state_from(self, buffer: np.ndarray, n_seen: int) -> dict[str, Any]:
        return {
            "n_seen": int(n_seen),
            "window": int(self.window_),
            "n_features": int(self.n_features_in_),
            "buffer": buffer.tolist(),
        }

    def _parse_state(self, state: object) -> tuple[np.ndarray, int]:
        if not isinstance(state, dict):
            raise DataError(f"state must be a dict from state_dict(); got {state!r}.")
        try:
            n_seen = state["n_seen"]
            rows = state["buffer"]
            window = state["window"]
            n_features = state["n_features"]
        except KeyError as exc:
            raise DataError(f"state has no {exc.args[0]!r} entry.") from None
        if window != self.window_ or n_features != self.n_features_in_:
            raise DataError(
                f"state is for window={window}, {n_features} variable(s); this model "
                f"has window={self.window_}, {self.n_features_in_} variable(s)."
            )
        if isinstance(n_seen, bool) or not isinstance(n_seen, int) or n_seen < 0:
            raise DataError(
                f"state 'n_seen' must be a non-negative int; got {n_seen!r}."
            )
        buffer = np.asarray(rows, dtype=np.float64).reshape(-1, self.n_features_in_)
        expected = min(n_seen, self.window_ - 1)
        if buffer.shape[0] != expected or not np.isfinite(buffer).all():
            raise DataError(
                f"state 'buffer' must hold {expected} finite row(s) of "
                f"{self.n_features_in_} values; got {buffer.shape[0]}."
            )
        return buffer, n_seen

    def state_dict(self) -> dict[str, Any]:
        """Return the stream state as a JSON-able dict.

        Returns
        -------
        dict
            ``{"n_seen", "window", "n_features", "buffer"}``, where ``buffer``
            holds the last ``min(n_seen, window - 1)`` samples.
        """
        check_is_fitted(self, "sigma_")
        return self._state_from(self._buffer, self._n_seen)

    def load_state_dict(self, state: dict[str, Any]) -> CausalWaveletDenoiser:
        """Continue the stream from a state written by :meth:`state_dict`.

        Parameters
        ----------
        state : dict
            The saved state.

        Returns
        -------
        self

        Raises
        ------
        DataError
            If the state is malformed or belongs to another configuration.
        """
        check_is_fitted(self, "sigma_")
        self._buffer, self._n_seen = self._parse_state(state)
        return self

    # -- serialisation ----------------------------------------------------------------

    def to_dict(self, *, include_state: bool = False) -> dict[str, Any]:
        """Return a JSON-able dict of the parameters and fitted sigmas.

        Parameters
        ----------
        include_state : bool, default False
            Also store the stream state (to resume a stream later).

        Returns
        -------
        dict
        """
        data = self._base_dict()
        if include_state and data["fitted"] is not None:
            data["state"] = self.state_dict()
        return data

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> CausalWaveletDenoiser:
        """Rebuild a transformer written by :meth:`to_dict`.

        Parameters
        ----------
        data : dict
            Output of :meth:`to_dict`.

        Returns
        -------
        CausalWaveletDenoiser

        Raises
        ------
        ModelFileError
            If ``data`` is not such a dict or is corrupt.
        """
        obj, data = cls._rebuild(data)
        if data["fitted"] is not None:
            obj._build()
            obj.reset()
            if data.get("state") is not None:
                try:
                    obj.load_state_dict(data["state"])
                except DataError as exc:
                    raise ModelFileError(
                        f"stored stream state is invalid: {exc}"
                    ) from None
        return obj
