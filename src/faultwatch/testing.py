"""The detector conformance suite, for any detector (as scikit-learn ships
``check_estimator``).

:func:`check_detector` runs every check of the :class:`~faultwatch._base.Detector`
contract on a detector and raises :class:`ConformanceError` (an
``AssertionError``) naming the first check that fails and why. The checks are
also listed one by one (:data:`CHECKS`, :func:`run_check`), so a test suite can
parametrize over them; faultwatch's own ``tests/test_conformance.py`` runs them
over every registered detector. A detector written outside the package passes
them the same way::

    from faultwatch.testing import check_detector

    check_detector(lambda: MyDetector(window=5), train, test, fault_column="c")

What is checked: ``__init__`` only stores parameters and ``get_params`` /
``set_params`` round-trip; an unfitted detector refuses to score; ``fit`` is
deterministic, returns self and takes a list of runs; ``evaluate`` is pure and
returns one :class:`~faultwatch._base.Result` row per sample; the state
round-trips through JSON; chunked evaluation equals one call; ``to_dict`` /
``from_dict`` (and, for a registered detector, the model file) give identical
results; the online monitor streams it with checkpoint and resume; bad input
(NaN, inf, text, a missing variable, too few rows, a constant variable) gives a
:class:`~faultwatch.exceptions.DataError`; every row with a missing value is
scored or marked; and, for a detector with a partitioned-fit hook
(``partitioned_fit``), the fit from merged moments or by folds over the runs
apart equals ``fit`` on the list of runs (:func:`fit_partitioned`,
:func:`assert_models_close`). With ``fault_column`` the suite also checks that a
gross fault on that column raises more alarms than normal data and is blamed on
it.

May import: NumPy, pandas, :mod:`faultwatch._base`, :mod:`faultwatch.exceptions`,
:mod:`faultwatch.io`, :mod:`faultwatch.moments`, :mod:`faultwatch.quality`,
:mod:`faultwatch.streaming`.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from itertools import pairwise
from typing import Any

import numpy as np
import pandas as pd

from ._base import Detector, Result, detector_class
from .exceptions import DataError, ModelFileError, NotFittedError
from .moments import InMemoryRuns, run_moments

__all__ = [
    "CHECKS",
    "ConformanceError",
    "DetectorCase",
    "assert_models_close",
    "check_detector",
    "fit_partitioned",
    "run_check",
]


class ConformanceError(AssertionError):
    """A detector failed a conformance check (the message names the check)."""


@dataclass
class DetectorCase:
    """A detector and its data, as the checks take them.

    Parameters
    ----------
    make : callable
        Returns a new unfitted detector with the parameters to check.
    train : DataFrame
        Normal training data (at least a few hundred rows).
    test : DataFrame
        Normal test data with the same columns (at least 200 rows).
    fault_column : str, optional
        A variable a gross fault (a bias of 6 standard deviations on the second
        half of ``test``) must be detected on and blamed on; None skips those
        two checks.
    """

    make: Callable[[], Detector]
    train: pd.DataFrame
    test: pd.DataFrame
    fault_column: str | None = None
    _fitted: Detector | None = field(default=None, repr=False)

    def fitted(self) -> Detector:
        """The detector fitted on ``train`` (fitted once, then shared)."""
        if self._fitted is None:
            self._fitted = self.make().fit(self.train)
        return self._fitted

    @property
    def column(self) -> str:
        """The column bad cells are put in: ``fault_column``, else the last
        variable."""
        if self.fault_column is not None:
            return self.fault_column
        return self.fitted().variables_[-1]

    def faulty(self) -> pd.DataFrame:
        """``test`` with a bias of 6 standard deviations on ``column`` in its
        second half."""
        bad = self.test.copy()
        column = self.column
        bad.loc[len(bad) // 2 :, column] += 6.0 * self.test[column].std()
        return bad


def _fail(message: str) -> None:
    raise ConformanceError(message)


def _same_arrays(a: Any, b: Any, what: str, rtol: float = 0.0) -> None:
    a, b = np.asarray(a), np.asarray(b)
    if a.shape != b.shape:
        _fail(f"{what}: shape {a.shape} != {b.shape}.")
    if a.dtype == bool or b.dtype == bool:
        if not np.array_equal(a, b):
            _fail(f"{what}: differs at {int(np.flatnonzero(a != b)[0])}.")
        return
    try:
        np.testing.assert_allclose(a, b, rtol=rtol, atol=0, equal_nan=True)
    except AssertionError as exc:
        _fail(f"{what}: {str(exc).strip()}")


def _same_result(a: Result, b: Result, what: str, rtol: float = 0.0) -> None:
    if list(a.statistics) != list(b.statistics):
        _fail(f"{what}: statistics {list(a.statistics)} != {list(b.statistics)}.")
    for name in a.statistics:
        _same_arrays(a.statistics[name], b.statistics[name], f"{what}, {name}", rtol)
        _same_arrays(a.limits[name], b.limits[name], f"{what}, {name} limit", rtol)
        _same_arrays(a.exceed[name], b.exceed[name], f"{what}, alarm_{name}")
    _same_arrays(a.alarm, b.alarm, f"{what}, alarm")
    if a.blame is not None:
        try:
            np.testing.assert_allclose(
                a.blame.to_numpy(),
                b.blame.to_numpy(),
                rtol=max(rtol, 1e-12),
                atol=1e-12,
            )
        except AssertionError as exc:
            _fail(f"{what}, blame: {str(exc).strip()}")


def _raises(error: type[Exception], call: Callable[[], Any], what: str) -> Exception:
    try:
        call()
    except error as exc:
        return exc
    except Exception as exc:
        _fail(f"{what}: raised {type(exc).__name__} ({exc}), not {error.__name__}.")
    _fail(f"{what}: no {error.__name__} was raised.")
    raise AssertionError  # pragma: no cover - _fail raises


def _say(exc: Exception, pattern: str, what: str) -> None:
    import re

    if not re.search(pattern, str(exc)):
        _fail(f"{what}: the message {str(exc)!r} does not match {pattern!r}.")


# -- the checks -------------------------------------------------------------------


def check_parameters(case: DetectorCase) -> None:
    """``__init__`` only stores its parameters; ``get_params`` rebuilds the
    detector; ``set_params`` returns self and refuses unknown names."""
    detector = case.make()
    params = detector.get_params()
    if set(vars(detector)) != set(params):
        _fail(
            f"__init__ sets {sorted(vars(detector))}, but the parameters are "
            f"{sorted(params)} (__init__ must only store its parameters)."
        )
    rebuilt = type(detector)(**params)
    if rebuilt.get_params() != params:
        _fail("a detector rebuilt from get_params() has other parameters.")
    if detector.set_params(**params) is not detector:
        _fail("set_params does not return self.")
    _raises(TypeError, lambda: detector.set_params(no_such_parameter=1), "set_params")


def check_unfitted(case: DetectorCase) -> None:
    """An unfitted detector says so and refuses to score."""
    detector = case.make()
    if detector.is_fitted():
        _fail("is_fitted() is True before fit.")
    _raises(NotFittedError, lambda: detector.evaluate(case.test), "evaluate unfitted")


def check_fit(case: DetectorCase) -> None:
    """``fit`` returns self, is deterministic, and takes a list of runs."""
    first = case.make()
    if first.fit(case.train) is not first:
        _fail("fit does not return self.")
    if not first.is_fitted():
        _fail("is_fitted() is False after fit.")
    if case.make().fit(case.train).fingerprint() != first.fingerprint():
        _fail("two fits on the same data give different models.")
    half = len(case.train) // 2
    runs = [
        case.train.iloc[:half].reset_index(drop=True),
        case.train.iloc[half:].reset_index(drop=True),
    ]
    detector = case.make().fit(runs)
    order = [str(c) for c in case.train.columns if c in detector.variables_]
    if detector.variables_ != order:
        _fail(f"fit on a list of runs reads {detector.variables_}, not {order}.")


def check_evaluate_is_pure(case: DetectorCase) -> None:
    """``evaluate`` changes nothing in the detector and repeats exactly."""
    detector = case.fitted()
    keys = set(vars(detector))
    before = detector.fingerprint()
    first = detector.evaluate(case.faulty())
    second = detector.evaluate(case.faulty())
    if set(vars(detector)) != keys or detector.fingerprint() != before:
        _fail("evaluate changed the fitted detector.")
    _same_result(first, second, "two evaluate calls")


def check_result(case: DetectorCase) -> None:
    """One result row per sample, finite statistics, the common fields."""
    detector = case.fitted()
    result = detector.evaluate(case.test)
    n = len(case.test)
    if not isinstance(result, Result) or len(result) != n:
        _fail(f"evaluate must return a Result of {n} rows.")
    if result.alarm.dtype != bool or result.alarm.shape != (n,):
        _fail("Result.alarm must be a bool array of one entry per sample.")
    for name, values in result.statistics.items():
        if values.shape != (n,) or not np.isfinite(values).all():
            _fail(f"statistic {name!r} must be finite, one value per sample.")
        if result.limits[name].shape != (n,):
            _fail(f"the limit of {name!r} must have one value per sample.")
    frame = result.to_frame()
    if len(frame) != n or "alarm" not in frame:
        _fail("Result.to_frame() must have one row per sample and 'alarm'.")
    if not isinstance(result.state, detector.state_type):
        _fail(
            f"Result.state is a {type(result.state).__name__}, not the detector's "
            f"state_type {detector.state_type.__name__}."
        )
    if result.severity.shape != (n,):
        _fail("Result.severity must have one value per sample.")


def check_state_json(case: DetectorCase) -> None:
    """The state round-trips through JSON and continues the series the same."""
    detector = case.fitted()
    head = detector.evaluate(case.test.iloc[:100])
    text = json.dumps(head.state.to_dict(), allow_nan=False)
    state = detector.state_type.from_dict(json.loads(text))
    direct = detector.evaluate(case.test.iloc[100:], state=head.state)
    restored = detector.evaluate(case.test.iloc[100:], state=state)
    _same_result(direct, restored, "scoring from the JSON state")


#: Chunk boundaries of :func:`check_chunked` (within the first 200 test rows,
#: single-row chunks included).
CHUNK_CUTS: tuple[tuple[int, ...], ...] = ((1,), (57, 58, 131), (3, 90, 91, 92, 199))


def check_chunked(
    case: DetectorCase, cuts: Sequence[Sequence[int]] = CHUNK_CUTS
) -> None:
    """Evaluating in chunks, each with the previous chunk's state, equals one
    call on the whole series (1e-10)."""
    detector = case.fitted()
    data = case.faulty().iloc[: max(200, max(max(c) for c in cuts) + 1)]
    data = data.reset_index(drop=True)
    batch = detector.evaluate(data)
    for chunking in cuts:
        bounds = [0, *sorted(chunking), len(data)]
        parts, state = [], None
        for lo, hi in pairwise(bounds):
            part = detector.evaluate(data.iloc[lo:hi], state=state)
            parts.append(part)
            state = part.state
        what = f"chunked evaluation (cuts {list(chunking)}) vs one call"
        _same_arrays(
            np.concatenate([p.alarm for p in parts]), batch.alarm, f"{what}, alarm"
        )
        for name in batch.statistics:
            joined = np.concatenate([p.statistics[name] for p in parts])
            limit = np.concatenate([p.limits[name] for p in parts])
            try:
                np.testing.assert_allclose(
                    joined, batch.statistics[name], rtol=1e-10, atol=1e-12
                )
                np.testing.assert_allclose(limit, batch.limits[name], rtol=1e-10)
            except AssertionError as exc:
                _fail(f"{what}, {name}: {str(exc).strip()}")


def check_model_file(case: DetectorCase) -> None:
    """``to_dict`` -> JSON -> ``from_dict`` gives the same model and results;
    so does the model file of a registered detector."""
    from .io import load_model, save_model

    detector = case.fitted()
    text = json.dumps(detector.to_dict(), allow_nan=False)
    loaded = type(detector).from_dict(json.loads(text))
    if loaded.fingerprint() != detector.fingerprint():
        _fail("from_dict(to_dict()) gives another model (fingerprint).")
    want = detector.evaluate(case.faulty())
    _same_result(loaded.evaluate(case.faulty()), want, "the model from to_dict")
    try:
        registered = detector_class(detector.kind) is type(detector)
    except ModelFileError:
        registered = False
    if not registered:
        return
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "model.json"
        save_model(path, detector)
        from_file = load_model(path).monitor
    if type(from_file) is not type(detector):
        _fail(f"the model file loads as a {type(from_file).__name__}.")
    if from_file.fingerprint() != detector.fingerprint():
        _fail("the model file gives another model (fingerprint).")
    _same_result(from_file.evaluate(case.faulty()), want, "the model file")


def check_online_monitor(case: DetectorCase) -> None:
    """The online monitor streams it, with a checkpoint and resume in the
    middle, as one pass; a checkpoint of another model is refused."""
    from .streaming import OnlineMonitor

    detector = case.fitted()
    X = case.faulty()[detector.variables_].to_numpy()
    full = OnlineMonitor(detector, contributions=True).update(X)
    first = OnlineMonitor(detector, contributions=True)
    a = first.update(X[:150])
    b = first.update(X[150:151])
    checkpoint = json.loads(json.dumps(first.state_dict()))
    c = OnlineMonitor.restore(detector, checkpoint).update(X[151:])
    _same_arrays(
        np.concatenate([a.alarm, b.alarm, c.alarm]),
        full.alarm,
        "streaming with checkpoint and resume, alarm",
    )
    events = [*a.closed_events, *b.closed_events, *c.closed_events]
    if [e["start"] for e in events] != [e["start"] for e in full.closed_events]:
        _fail("streaming with checkpoint and resume gives other alarm events.")
    other = case.make().fit(case.train.iloc[: len(case.train) // 2 + 1])
    state = OnlineMonitor(other).state_dict()
    exc = _raises(
        DataError,
        lambda: OnlineMonitor(detector).load_state_dict(state),
        "a checkpoint of another model",
    )
    _say(exc, "checkpoint", "a checkpoint of another model")


def check_detects_and_blames(case: DetectorCase) -> None:
    """A gross fault on ``fault_column`` raises more alarms than normal data
    (over half of its rows) and is blamed on that column."""
    if case.fault_column is None:
        return
    detector = case.fitted()
    half = len(case.test) // 2
    normal = detector.evaluate(case.test).alarm[half:].mean()
    data = case.faulty()
    faulty = detector.evaluate(data).alarm[half:].mean()
    if not faulty > max(0.5, normal):
        _fail(
            f"a gross fault on {case.fault_column!r} alarms on {faulty:.0%} of its "
            f"rows (normal data: {normal:.0%})."
        )
    blame = detector.blame(data.iloc[half + 50 :].reset_index(drop=True))
    if list(blame.columns) != detector.blame_names():
        _fail("blame's columns are not blame_names().")
    if blame.abs().mean().idxmax() != case.fault_column:
        _fail(
            f"the fault on {case.fault_column!r} is blamed on "
            f"{blame.abs().mean().idxmax()!r}."
        )


def check_bad_input(case: DetectorCase) -> None:
    """NaN (naming row and column), inf, text (naming the column) and a missing
    variable are refused with a DataError."""
    detector = case.fitted()
    column = case.column
    bad = case.test.copy()
    bad.loc[7, column] = np.nan
    exc = _raises(DataError, lambda: detector.evaluate(bad), "NaN in the data")
    _say(exc, rf"NaN.*row 7.*'{column}'", "NaN in the data")
    bad = case.test.copy()
    bad.loc[3, column] = np.inf
    exc = _raises(DataError, lambda: detector.evaluate(bad), "inf in the data")
    _say(exc, "inf", "inf in the data")
    text = case.test.astype(object)
    text.loc[5, column] = "I/O Timeout"
    exc = _raises(DataError, lambda: detector.evaluate(text), "text in the data")
    _say(exc, rf"'{column}'.*non-numeric", "text in the data")
    exc = _raises(
        DataError,
        lambda: detector.evaluate(case.test.drop(columns=[column])),
        "a missing variable",
    )
    _say(exc, column, "a missing variable")


def check_bad_training_data(case: DetectorCase) -> None:
    """Two training rows, or a constant variable (named), are refused."""
    _raises(DataError, lambda: case.make().fit(case.train.iloc[:2]), "two rows")
    column = case.column
    bad = case.train.copy()
    bad[column] = 1.0
    exc = _raises(DataError, lambda: case.make().fit(bad), "a constant variable")
    _say(exc, column, "a constant variable")


def check_every_row_scored_or_marked(case: DetectorCase) -> None:
    """With missing cells, every row has an output row: scored (a detector
    that ``supports_missing``) or marked with an empty alarm."""
    from .quality import score_rows

    detector = case.fitted()
    column = case.column
    holes = case.test.copy()
    holes.loc[[40, 41], column] = np.nan
    frame = score_rows(detector, holes).to_frame()
    n = len(case.test)
    if len(frame) != n:
        _fail(f"score_rows gave {len(frame)} rows for {n}.")
    if frame["n_missing"].tolist() != [int(i in (40, 41)) for i in range(n)]:
        _fail("n_missing does not count the missing cells of each row.")
    if frame.loc[40, "status"] == "ok" or frame.loc[39, "status"] != "ok":
        _fail("status does not mark the rows with a missing value.")
    if detector.supports_missing:
        if frame.loc[40, "status"] != f"missing: {column}":
            _fail(f"status of a row missing {column!r}: {frame.loc[40, 'status']!r}.")
    elif not frame.loc[[40, 41], "alarm"].isna().all() or (
        frame["alarm"].notna().sum() != n - 2
    ):
        _fail("rows not scored must have an empty alarm (and only they).")


def fit_partitioned(
    detector: Detector, runs: Sequence[pd.DataFrame], *, batch_rows: int | None = None
) -> Detector:
    """Fit ``detector`` through its partitioned-fit hook on runs held apart
    (in memory), as :mod:`faultwatch.dask` fits partitions.

    Parameters
    ----------
    detector : Detector
        Unfitted, with ``partitioned_fit`` ``"moments"`` or ``"folds"``.
    runs : sequence of DataFrame
        The runs, with the same columns.
    batch_rows : int, optional
        Hand each run over in batches of this many rows.

    Returns
    -------
    The fitted detector.
    """
    names = [str(c) for c in runs[0].columns]
    arrays = [run[names].to_numpy(dtype=np.float64) for run in runs]
    if detector.partitioned_fit == "moments":
        plan = detector.moments_plan()
        return detector.fit_run_moments(
            run_moments(arrays, names, plan, batch_rows=batch_rows)
        )
    return detector.fit_folds(InMemoryRuns(arrays, names, batch_rows=batch_rows))


def _same_up_to_sign(a: np.ndarray, b: np.ndarray, tol: float) -> bool:
    """Rows of ``a`` equal those of ``b`` up to one sign per row."""
    signs = np.sign(np.sum(a * b, axis=1, keepdims=True))
    signs[signs == 0] = 1.0
    return bool(np.allclose(a * signs, b, rtol=0, atol=tol * np.abs(b).max()))


def assert_models_close(got: Any, expected: Any, tol: float, path: str = "") -> None:
    """Every number of two ``to_dict`` trees within ``tol`` of the largest
    entry of its array; a matrix may match row by row up to sign (CVA
    states, PCA loadings of equal fits computed two ways).

    Raises
    ------
    ConformanceError
        Naming the first entry that differs.
    """
    if isinstance(expected, dict):
        if not isinstance(got, dict) or got.keys() != expected.keys():
            _fail(f"{path or 'the model'}: other entries.")
        for key, want in expected.items():
            assert_models_close(got[key], want, tol, f"{path}.{key}")
        return
    if isinstance(expected, bool | str) or expected is None:
        if got != expected:
            _fail(f"{path}: {got!r} != {expected!r}.")
        return
    if isinstance(expected, list) and expected and isinstance(expected[0], str):
        if got != expected:
            _fail(f"{path}: {got!r} != {expected!r}.")
        return
    a, b = np.asarray(got, dtype=float), np.asarray(expected, dtype=float)
    if a.shape != b.shape:
        _fail(f"{path}: shape {a.shape} != {b.shape}.")
    if b.size == 0:
        return
    scale = max(float(np.abs(b).max()), 1e-300)
    if np.allclose(a, b, rtol=0, atol=tol * scale):
        return
    if b.ndim == 2 and (_same_up_to_sign(a, b, tol) or _same_up_to_sign(a.T, b.T, tol)):
        return
    worst = float(np.max(np.abs(a - b)))
    _fail(f"{path}: differs by {worst:.3g} (tolerance {tol * scale:.3g}).")


def check_partitioned_fit(case: DetectorCase) -> None:
    """For a detector with a partitioned-fit hook: the fit through the hook on
    three runs held apart (fed in batches) equals ``fit`` on the list of runs
    (1e-10 of each array's largest entry), and scores the same alarms."""
    probe = case.make()
    if not probe.partitioned_fit:
        return
    n = len(case.train)
    bounds = [0, n // 4, (2 * n) // 3, n]
    runs = [
        case.train.iloc[lo:hi].reset_index(drop=True) for lo, hi in pairwise(bounds)
    ]
    expected = case.make().fit(runs)
    got = fit_partitioned(case.make(), runs, batch_rows=97)
    try:
        assert_models_close(got.to_dict(), expected.to_dict(), 1e-10)
    except ConformanceError as exc:
        _fail(f"the {probe.partitioned_fit} fit differs from fit on the runs: {exc}")
    _same_arrays(
        got.evaluate(case.faulty()).alarm,
        expected.evaluate(case.faulty()).alarm,
        f"alarms of the {probe.partitioned_fit} fit and of fit on the runs",
    )


#: Every check, by name, in the order :func:`check_detector` runs them.
CHECKS: dict[str, Callable[[DetectorCase], None]] = {
    "parameters": check_parameters,
    "unfitted": check_unfitted,
    "fit": check_fit,
    "evaluate_is_pure": check_evaluate_is_pure,
    "result": check_result,
    "state_json": check_state_json,
    "chunked": check_chunked,
    "model_file": check_model_file,
    "online_monitor": check_online_monitor,
    "detects_and_blames": check_detects_and_blames,
    "bad_input": check_bad_input,
    "bad_training_data": check_bad_training_data,
    "every_row_scored_or_marked": check_every_row_scored_or_marked,
    "partitioned_fit": check_partitioned_fit,
}


def run_check(name: str, case: DetectorCase) -> None:
    """Run one check of :data:`CHECKS`.

    Raises
    ------
    ConformanceError
        ``"<Detector> fails <name>: <why>"``; an unexpected exception inside
        the check is reported the same way.
    KeyError
        An unknown check name.
    """
    check = CHECKS[name]
    label = type(case.make()).__name__
    try:
        check(case)
    except ConformanceError as exc:
        raise ConformanceError(f"{label} fails {name!r}: {exc}") from None
    except Exception as exc:
        raise ConformanceError(
            f"{label} fails {name!r}: {type(exc).__name__}: {exc}"
        ) from exc


def check_detector(
    make: Detector | Callable[[], Detector],
    train: pd.DataFrame,
    test: pd.DataFrame,
    *,
    fault_column: str | None = None,
    skip: Sequence[str] = (),
) -> None:
    """Check that a detector honours the :class:`~faultwatch._base.Detector`
    contract.

    Parameters
    ----------
    make : Detector or callable
        An unfitted detector with the parameters to check (copied through
        ``get_params``), or a function returning a new one.
    train, test : DataFrame
        Normal training and test data with the same columns (a few hundred
        rows each; ``test`` at least 200).
    fault_column : str, optional
        A variable a gross fault must be detected and blamed on.
    skip : sequence of str
        Names of :data:`CHECKS` not to run.

    Raises
    ------
    ConformanceError
        At the first check that fails, naming it and what went wrong.

    Examples
    --------
    >>> import numpy as np, pandas as pd
    >>> from faultwatch import PCAMonitor
    >>> rng = np.random.default_rng(0)
    >>> mixing = rng.normal(size=(2, 4))
    >>> data = lambda n: pd.DataFrame(
    ...     rng.normal(size=(n, 2)) @ mixing + 0.3 * rng.normal(size=(n, 4)),
    ...     columns=list("abcd"))
    >>> check_detector(PCAMonitor(n_components=2), data(600), data(300))
    """
    if callable(make):
        factory: Callable[[], Detector] = make
    else:  # a detector: new ones from its class and parameters
        template, params = make, make.get_params()

        def factory() -> Detector:
            return type(template)(**params)

    case = DetectorCase(factory, train, test, fault_column)
    unknown = sorted(set(skip) - set(CHECKS))
    if unknown:
        raise KeyError(f"unknown checks {unknown}; the checks: {list(CHECKS)}.")
    for name in CHECKS:
        if name not in skip:
            run_check(name, case)
