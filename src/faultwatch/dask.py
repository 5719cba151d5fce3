"""Scale-out on Dask: fit from partitioned data, score partitions in parallel.

The same code runs on a laptop (a ``distributed.LocalCluster``), on a cluster
started with ``dask scheduler`` / ``dask worker`` (or dask-kubernetes, or any
scheduler address), and on Dask's local schedulers:

- :func:`find_partitions` lists the partitions of a directory (Hive layout
  ``key=value/`` welcome), a glob or a file: every ``.parquet``/``.csv`` file is
  one partition, and the partitions in natural path order form one series.
- :func:`fit_partitions` fits a detector through its partitioned-fit hook
  (``Detector.partitioned_fit``): for one fitted from moments it computes the
  :class:`~faultwatch.moments.RunMoments` the detector asks for per partition
  (count, mean, scatter; windows inside each partition, never across a
  partition's start), tree-reduces them and hands them to the detector; one
  fitted by folds runs its own passes on the partitions as a
  :class:`~faultwatch.moments.RunSource` (:class:`PartitionRuns`: a task where
  each partition is read, merges and fits deferred on the cluster). Either way
  the model equals the in-memory fit on the list of partitions to rounding;
  this module knows no detector.
- :func:`score_partitions` scores every partition with a saved model and writes
  one Parquet file per partition; a Parquet partition is read, scored and
  written in blocks of rows (its row groups one at a time), so a worker holds
  one block, not one partition. Each block is scored by
  :func:`faultwatch.scoring.score_table`, as ``faultwatch monitor`` scores a
  table (missing values, gap restarts, data-quality columns), its
  :class:`~faultwatch.scoring.ScoringState` carried from partition to
  partition (a chain of tasks), so the output equals ``monitor`` on the
  concatenation; a detector whose rows are independent
  (``rows_independent``, fixed limits) without a data-quality reference
  scores all partitions in parallel. The output is written into a
  temporary directory and renamed when complete, so a failed job leaves no
  output that looks complete.
- :func:`fit_dask` and :func:`evaluate_dask` take dask arrays and dask
  DataFrames (each block/partition is one run, or one piece of the series).
- :func:`open_client` starts a ``LocalCluster`` or connects to a scheduler.

Every function takes ``client=None``: a ``distributed.Client`` (or any Dask
scheduler accepted by ``dask.compute``); None uses Dask's current default.

May import: dask and distributed (only this module and
:mod:`faultwatch.fleet`'s Dask path do, and ``import faultwatch`` never imports
either), NumPy, pandas, pyarrow and the faultwatch library below the CLI
(``io``, ``moments``, ``monitor``, ``alarms``, ``thresholds``, ``_base``,
``scoring``).
"""

from __future__ import annotations

import contextlib
import glob
import json
import os
import re
import shutil
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import dask
import numpy as np
import pandas as pd

from .exceptions import DataError, FaultwatchError
from .io.batches import iter_table_batches
from .moments import (
    RunMoments,
    RunMomentsAccumulator,
    merge_run_moments,
    tree_reduce,
)

__all__ = [
    "Partition",
    "PartitionRuns",
    "ScoreReport",
    "check_fittable",
    "compute",
    "evaluate_dask",
    "find_partitions",
    "fit_dask",
    "fit_partitions",
    "open_client",
    "partition_moments",
    "partition_rows",
    "score_partitions",
]

#: File types read as partitions.
TABLE_SUFFIXES = (".parquet", ".csv", ".txt")

#: The manifest a complete output directory holds (written last).
MANIFEST = "_manifest.json"


# ---------------------------------------------------------------------------
# partitions and clients
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class Partition:
    """One partition: a file, and the Hive keys of its directories.

    Attributes
    ----------
    path : str
    keys : dict of str to str
        ``{"asset": "P7"}`` for ``.../asset=P7/part-0.parquet``.
    """

    path: str
    keys: dict[str, str] = field(default_factory=dict)

    @property
    def name(self) -> str:
        """The file name without its suffix."""
        return Path(self.path).stem


def _natural_key(text: str) -> list[object]:
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", text)]


def _hive_keys(relative: Path) -> dict[str, str]:
    keys: dict[str, str] = {}
    for part in relative.parent.parts:
        key, sep, value = part.partition("=")
        if sep and key:
            keys[key] = value
    return keys


def find_partitions(source: str | Path | Sequence[str | Path]) -> list[Partition]:
    """The partitions of a directory, a glob, a file, or a list of them.

    A directory is searched recursively for ``.parquet``, ``.csv`` and ``.txt``
    files (names starting with ``_`` or ``.`` are skipped, as Dask and Spark
    write them); ``key=value`` directories give each partition its Hive keys.
    The partitions are in natural path order (``part-2`` before ``part-10``):
    the order of the series.

    Parameters
    ----------
    source : str, Path or sequence of them

    Returns
    -------
    list of Partition

    Raises
    ------
    DataError
        Nothing found.

    Examples
    --------
    >>> find_partitions("no/such/dir")
    Traceback (most recent call last):
    ...
    faultwatch.exceptions.DataError: no/such/dir: no such file, directory or glob match.
    """
    if isinstance(source, str | Path):
        sources: list[str | Path] = [source]
    else:
        sources = list(source)
    found: list[Partition] = []
    for item in sources:
        text = str(item)
        path = Path(text)
        if path.is_dir():
            files = [
                f
                for f in path.rglob("*")
                if f.is_file()
                and f.suffix.lower() in TABLE_SUFFIXES
                and not any(p.startswith(("_", ".")) for p in f.relative_to(path).parts)
            ]
            files.sort(key=lambda f: _natural_key(str(f.relative_to(path))))
            found += [Partition(str(f), _hive_keys(f.relative_to(path))) for f in files]
        elif path.is_file():
            found.append(Partition(text))
        elif glob.has_magic(text):
            matches = sorted(glob.glob(text, recursive=True), key=_natural_key)
            found += [
                Partition(m)
                for m in matches
                if Path(m).is_file() and Path(m).suffix.lower() in TABLE_SUFFIXES
            ]
        else:
            raise DataError(f"{text}: no such file, directory or glob match.")
    if not found:
        shown = ", ".join(str(s) for s in sources)
        raise DataError(f"{shown}: no .parquet or .csv partitions found.")
    return found


@contextlib.contextmanager
def open_client(
    workers: int | None = None,
    scheduler: str | None = None,
    *,
    memory_limit: str | float | None = "auto",
) -> Iterator[Any]:
    """A ``distributed.Client``: on a new ``LocalCluster``, or on a scheduler.

    Parameters
    ----------
    workers : int, optional
        Worker processes of the local cluster (one thread each; default: the
        number of CPUs). Not with ``scheduler``.
    scheduler : str, optional
        Address of a running scheduler (``tcp://host:8786``, as printed by
        ``dask scheduler``).
    memory_limit : str or float, optional
        Per local worker (Dask's ``"auto"`` by default).

    Yields
    ------
    distributed.Client
        Closed on exit (and the local cluster shut down).

    Raises
    ------
    DataError
        Both ``workers`` and ``scheduler``, or a bad worker count.
    FaultwatchError
        distributed is not installed, or the scheduler cannot be reached.
    """
    try:
        import logging

        from distributed import Client, LocalCluster
    except ImportError as exc:  # pragma: no cover - the extra is installed in CI
        raise FaultwatchError(
            "--engine dask needs Dask's distributed scheduler: "
            "pip install 'faultwatch[dask]'."
        ) from exc
    if workers is not None and scheduler is not None:
        raise DataError("Give either --workers (a local cluster) or --scheduler.")
    if scheduler is not None:
        try:
            client = Client(scheduler, timeout="20s")
        except (OSError, TimeoutError) as exc:
            raise FaultwatchError(
                f"cannot reach the Dask scheduler at {scheduler} ({exc})."
            ) from None
        try:
            yield client
        finally:
            client.close()
        return
    n = (os.cpu_count() or 1) if workers is None else int(workers)
    if n < 1:
        raise DataError(f"--workers must be at least 1; got {n}.")
    cluster = LocalCluster(
        n_workers=n,
        threads_per_worker=1,
        processes=True,
        # None would still serve HTTP on the default port 8787 (a UserWarning,
        # an error under pytest, when another cluster holds it): a free port
        dashboard_address=":0",
        host="127.0.0.1",
        memory_limit=memory_limit,
        silence_logs=logging.ERROR,
    )
    client = Client(cluster)
    try:
        yield client
    finally:
        client.close()
        cluster.close()


def compute(*graphs: Any, client: Any = None, collect: bool = False) -> tuple[Any, ...]:
    """``dask.compute`` on ``client`` (None: Dask's default), with Dask's own
    failures (a task's worker died too often) turned into one clear error.

    Parameters
    ----------
    *graphs
        Dask collections or delayed objects.
    client : distributed.Client or scheduler, optional
        None uses Dask's current default.
    collect : bool
        On a ``distributed`` client, fetch each result as soon as its task
        finishes and release it on the worker (``as_completed``), so results
        that wait for the whole job (one per partition) do not pile up in a
        worker's memory; the order of the results is kept.

    Returns
    -------
    tuple
        One result per graph, in order.

    Raises
    ------
    FaultwatchError
        If workers died or the scheduler went away.
    """
    try:
        if client is None:
            return dask.compute(*graphs)
        if collect and hasattr(client, "compute"):
            from distributed import as_completed

            futures = client.compute(list(graphs))
            where = {future.key: k for k, future in enumerate(futures)}
            results: list[Any] = [None] * len(futures)
            for future, result in as_completed(futures, with_results=True):
                results[where[future.key]] = result
                future.release()
            return tuple(results)
        return dask.compute(*graphs, scheduler=client)
    except FaultwatchError:
        raise
    except Exception as exc:
        name = type(exc).__name__
        if name in (
            "KilledWorker",
            "CancelledError",
            "CommClosedError",
            "FutureCancelledError",
        ):
            raise FaultwatchError(
                f"the Dask job failed: {name} ({exc}); workers died or the "
                "scheduler went away. No output was written."
            ) from exc
        raise


# ---------------------------------------------------------------------------
# fitting
# ---------------------------------------------------------------------------


def _read_options(**values: Any) -> Any:
    from .io import ReadOptions

    return ReadOptions(**values)


def partition_moments(
    path: str,
    kind: str,
    past: int,
    future: int,
    options: Any = None,
) -> RunMoments:
    """The :class:`~faultwatch.moments.RunMoments` of one partition file.

    Read in batches (:func:`faultwatch.io.batches.iter_table_batches`), so memory
    is one batch whatever the file's size; the partition is one run.

    Parameters
    ----------
    path : str
    kind, past, future
        From the detector's ``moments_plan()``.
    options : faultwatch.io.ReadOptions, optional
        Time column, excluded columns, NaN policy, separator, batch rows.

    Returns
    -------
    RunMoments
    """
    options = _read_options() if options is None else options
    system_memory_pool()
    accumulator: RunMomentsAccumulator | None = None
    for names, values in iter_table_batches(
        path,
        batch_rows=options.batch_rows,
        time_column=options.time_column,
        exclude=options.exclude,
        nan_policy=options.nan_policy,
        sep=options.sep,
    ):
        if accumulator is None:
            accumulator = RunMomentsAccumulator(kind, names, past=past, future=future)
        accumulator.update(values)
    assert accumulator is not None  # iter_table_batches raises on no rows
    return accumulator.finish()


def _merge_checked(a: RunMoments, b: RunMoments, source_b: str) -> RunMoments:
    try:
        return merge_run_moments(a, b)
    except DataError as exc:
        raise DataError(f"{source_b}: {exc}") from None


def _merge_pair(a: tuple[RunMoments, str], b: tuple[RunMoments, str]) -> tuple:
    return _merge_checked(a[0], b[0], b[1]), a[1]


def fit_partitions(
    source: str | Path | Sequence[str | Path] | Sequence[Partition],
    detector: Any,
    *,
    client: Any = None,
    time_column: str | None = "auto",
    exclude: Sequence[str] = (),
    nan_policy: str = "error",
    sep: str | None = None,
    batch_rows: int = 32768,
) -> Any:
    """Fit a detector from partitioned data, one task per partition.

    The detector says how (``partitioned_fit``, the hook of
    :class:`~faultwatch._base.Detector`). One fitted from moments (PCA, dynamic
    PCA, CVA) is fitted from the tree-reduced moments of the partitions
    (``moments_plan()``, ``fit_run_moments``). One fitted by folds (the
    cross-validated limits of calibrated CVA and drift-aware) runs its passes
    (``fit_folds``) on the partitions as a
    :class:`~faultwatch.moments.RunSource`: the partitions' row counts, per
    partition the moments of its part of every fold's training data, per
    partition the held-out statistics, scored where the partition is read.
    Only the held-out statistics come back (one or two floats per row, which
    the model keeps as its calibration values; ``combine="max"`` drift models
    also return the per-variable values, ``2 m`` floats per row).

    Parameters
    ----------
    source : path, glob, directory, or a list of them (or of Partition)
        See :func:`find_partitions`. Each partition is one run: the lag and
        past/future windows of the dynamic detectors never span two.
    detector : Detector
        Unfitted, with the wanted parameters (explicit ``lags`` for the CVA
        and dynamic PCA models), and ``partitioned_fit`` set.
    client : distributed.Client, optional
    time_column, exclude, nan_policy, sep, batch_rows
        As :func:`faultwatch.io.batches.iter_table_batches`.

    Returns
    -------
    The fitted detector; equal to ``detector.fit([partition tables])`` (PCA:
    to the fit on the concatenated rows) to rounding, folds included.

    Raises
    ------
    DataError
        A detector that cannot be fitted from partitions, bad cells (named by
        partition, column and row), partitions with different variables.
    """
    check_fittable(detector)
    parts = _as_partitions(source)
    options = _read_options(
        time_column=time_column,
        exclude=tuple(exclude),
        nan_policy=nan_policy,
        sep=sep,
        batch_rows=batch_rows,
    )
    if detector.partitioned_fit == "folds":
        return detector.fit_folds(PartitionRuns(parts, options, client))
    kind, past, future = detector.moments_plan()
    task = dask.delayed(_labelled_moments, pure=True)
    pieces = [task(p.path, kind, past, future, options) for p in parts]
    total = tree_reduce(pieces, dask.delayed(_merge_pair, pure=True))
    ((moments, _),) = compute(total, client=client)
    return detector.fit_run_moments(moments)


def check_fittable(detector: Any) -> None:
    """Refuse a detector :func:`fit_partitions` cannot fit (before any work).

    Parameters
    ----------
    detector : Detector
        Unfitted.

    Raises
    ------
    DataError
        A detector whose fit needs the data in one place, ``lags="ku"``, or bad
        parameters.
    """
    if detector.partitioned_fit == "moments":
        detector.moments_plan()
    else:  # fitted by folds, or (the protocol's default fold_plan) not at all
        detector.fold_plan()


def _batches(path: str, options: Any) -> Iterator[np.ndarray]:
    system_memory_pool()
    for _, values in iter_table_batches(
        path,
        batch_rows=options.batch_rows,
        time_column=options.time_column,
        exclude=options.exclude,
        nan_policy=options.nan_policy,
        sep=options.sep,
    ):
        yield values


def partition_rows(path: str, options: Any = None) -> tuple[int, tuple[str, ...]]:
    """The rows a fit reads from one partition, and its variables.

    A Parquet file read with ``nan_policy="error"`` is counted from its
    metadata (any bad cell stops the fit later anyway); otherwise the file is
    read and checked in batches.

    Parameters
    ----------
    path : str
    options : faultwatch.io.ReadOptions, optional

    Returns
    -------
    rows : int
    names : tuple of str
    """
    from .io.batches import table_columns

    options = _read_options() if options is None else options
    _, names = table_columns(
        path, time_column=options.time_column, exclude=options.exclude, sep=options.sep
    )
    if Path(path).suffix.lower() == ".parquet" and options.nan_policy == "error":
        import pyarrow.parquet as pq

        with pq.ParquetFile(path) as handle:
            return int(handle.metadata.num_rows), tuple(names)
    return sum(b.shape[0] for b in _batches(path, options)), tuple(names)


def _in_partition(path: str, options: Any, task: Any, *args: Any) -> Any:
    """``task(batches, *args)`` on the partition's batches; a DataError names
    the partition."""
    try:
        return task(_batches(path, options), *args)
    except DataError as exc:
        if str(exc).startswith(path):
            raise
        raise DataError(f"{path}: {exc}") from None


class PartitionRuns:
    """The partitions as a :class:`~faultwatch.moments.RunSource`: each task
    runs where its partition is read, on a Dask scheduler.

    Parameters
    ----------
    parts : list of Partition
    options : faultwatch.io.ReadOptions
    client : distributed.Client or None
    """

    def __init__(self, parts: list[Partition], options: Any, client: Any) -> None:
        self.parts = list(parts)
        self.options = options
        self.client = client

    def sizes(self) -> tuple[list[int], tuple[str, ...]]:
        """The row count of every partition (one parallel pass); all must have
        one set of names."""
        task = dask.delayed(partition_rows, pure=True)
        counted = compute(
            *[task(p.path, self.options) for p in self.parts], client=self.client
        )
        names = counted[0][1]
        for part, (_, other) in zip(self.parts, counted, strict=True):
            if other != names:
                raise DataError(
                    f"{part.path}: partitions have different variables: "
                    f"{list(other)} and {list(names)}."
                )
        return [int(c[0]) for c in counted], names

    def map(self, task: Any, args: Sequence[tuple[Any, ...]]) -> list[Any]:
        """``task(batches, *args[i])`` on partition ``i``, deferred."""
        run = dask.delayed(_in_partition, pure=True)
        return [
            run(p.path, self.options, task, *a)
            for p, a in zip(self.parts, args, strict=True)
        ]

    def call(self, function: Any, *args: Any) -> Any:
        """``function(*args)``, deferred."""
        return dask.delayed(function, pure=True)(*args)

    def share(self, value: Any) -> Any:
        """``value`` sent once to the tasks that take it."""
        return dask.delayed(value, pure=True, traverse=False)

    def compute(self, *values: Any) -> tuple[Any, ...]:
        """Compute on the client."""
        return tuple(compute(*values, client=self.client))


def _labelled_moments(
    path: str, kind: str, past: int, future: int, options: Any
) -> tuple[RunMoments, str]:
    return partition_moments(path, kind, past, future, options), path


def _as_partitions(source: Any) -> list[Partition]:
    if (
        isinstance(source, list | tuple)
        and source
        and all(isinstance(p, Partition) for p in source)
    ):
        return list(source)
    return find_partitions(source)


def _block_moments(
    block: Any, kind: str, past: int, future: int, names: tuple[str, ...]
) -> RunMoments:
    values = (
        block.to_numpy(dtype=np.float64) if isinstance(block, pd.DataFrame) else block
    )
    accumulator = RunMomentsAccumulator(kind, names, past=past, future=future)
    accumulator.update(np.asarray(values, dtype=np.float64))
    return accumulator.finish()


def fit_dask(
    X: Any,
    detector: Any,
    *,
    feature_names: Sequence[str] | None = None,
    client: Any = None,
) -> Any:
    """Fit a detector fitted from moments (PCA, dynamic PCA, CVA) on a dask
    array or dask DataFrame.

    Each row block of the array (each partition of the DataFrame) is one run:
    its moments are computed where it lives and tree-reduced.

    Parameters
    ----------
    X : dask.array.Array of shape (n, m) or dask.dataframe.DataFrame
        Numeric, finite.
    detector : Detector
        Unfitted, with ``partitioned_fit == "moments"``.
    feature_names : sequence of str, optional
        Variable names (default: the DataFrame's columns, or ``x0..``).
    client : distributed.Client, optional

    Returns
    -------
    The fitted detector.

    Examples
    --------
    >>> import dask.array as da
    >>> import numpy as np
    >>> from faultwatch import PCAMonitor
    >>> rng = np.random.default_rng(0)
    >>> X = rng.normal(size=(3000, 3)) @ [[1, 0.5, 0], [0, 1, 0.3], [0, 0, 1]]
    >>> blocks = da.from_array(X, chunks=(700, 3))
    >>> parallel = fit_dask(blocks, PCAMonitor(n_components=1))
    >>> single = PCAMonitor(n_components=1).fit(X)
    >>> bool(np.allclose(parallel.eigenvalues_, single.eigenvalues_, rtol=1e-12))
    True
    """
    kind, past, future = detector.moments_plan()
    if hasattr(X, "to_delayed") and hasattr(X, "columns"):  # dask DataFrame
        names = tuple(str(c) for c in (feature_names or X.columns))
        blocks = list(X.to_delayed())
    elif hasattr(X, "to_delayed") and getattr(X, "ndim", 0) == 2:  # dask array
        X = X.rechunk({1: -1})
        m = X.shape[1]
        names = tuple(str(v) for v in (feature_names or [f"x{i}" for i in range(m)]))
        blocks = list(X.to_delayed().ravel())
    else:
        raise DataError(
            "fit_dask takes a 2-D dask array or a dask DataFrame; got "
            f"{type(X).__name__} (fit in-memory data with detector.fit)."
        )
    task = dask.delayed(_block_moments, pure=True)
    pieces = [task(b, kind, past, future, names) for b in blocks]
    total = tree_reduce(pieces, dask.delayed(merge_run_moments, pure=True))
    (moments,) = compute(total, client=client)
    return detector.fit_run_moments(moments)


# ---------------------------------------------------------------------------
# scoring
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class ScoreReport:
    """What :func:`score_partitions` wrote.

    Attributes
    ----------
    output : Path
        The output directory (complete: it holds ``_manifest.json``).
    rows : int
    alarms : int
        Alarmed rows.
    exceed : dict of str to int
        Rows beyond each statistic's limit.
    events : DataFrame
        One row per alarm event over the whole series (events crossing a
        partition boundary are joined): ``start``, ``end`` (half-open rows),
        ``start_time``, ``end_time``, ``peak``, ``peak_row``.
    parts : list of dict
        Per partition: ``source``, ``file``, ``rows``, ``first_row``.
    rule, threshold : str
    """

    output: Path
    rows: int
    alarms: int
    exceed: dict[str, int]
    events: pd.DataFrame
    parts: list[dict[str, Any]]
    rule: str
    threshold: str


@dataclass(frozen=True)
class _PartOutcome:
    """A scored partition's summary; it travels to the client, which gathers
    one per partition, so its alarm runs are arrays (a 250 000-row partition of a
    1 % false-alarm rate has thousands: as Python tuples they took 1.2 MB per
    partition)."""

    rows: int
    alarms: int
    exceed: dict[str, int]
    runs: np.ndarray  # (n, 2) int64: start, end (local rows)
    peaks: np.ndarray  # (n,) float64: largest severity of each run
    peak_rows: np.ndarray  # (n,) int64: where (local row)
    first_time: Any
    last_time: Any
    times: np.ndarray | None  # (n, 2): time at each run's start and end - 1
    rule: str
    threshold: str


def _model_columns(
    detector: Any,
    metadata: dict,
    columns: Sequence[str],
    ignore_extra: bool,
    source: str,
) -> list[str]:
    """The model's variables among a partition's columns (as ``faultwatch
    monitor`` takes them, :func:`faultwatch.io.model_columns`): excluded columns
    left out, missing ones refused, extra ones refused unless ``ignore_extra``."""
    from .io import model_columns

    present, _ = model_columns(
        list(columns),
        list(detector.variables_),
        left_out=set(metadata.get("excluded_columns", [])),
        optional=set(detector.optional_variables_),
        ignore_extra=ignore_extra,
        source=source,
    )
    return present


@dataclass(frozen=True)
class _Block:
    """Consecutive rows of one partition: the model's variables, the time and
    the cells that held a status word (``Table.status`` of those columns)."""

    data: pd.DataFrame
    time: pd.Series | None
    time_name: str | None
    status: np.ndarray | None = None


def _batch_columns(path: str, options: Any) -> tuple[str | None, list[str]] | None:
    """The time column and the variables of a partition that can be read in
    batches with the rows and numbers of one :func:`faultwatch.io.read_table`
    call, else None: a wide Parquet file (no long layout to pivot), a time
    column of numbers or date-times (no text to sniff a format from), missing
    values refused or dropped row by row and text refused. CSV files and the
    other options are read whole."""
    if Path(path).suffix.lower() != ".parquet":
        return None
    if options.nan_policy not in ("error", "drop") or options.non_numeric != "error":
        return None
    import pyarrow.parquet as pq
    import pyarrow.types as pat

    from .io import is_long_layout  # the layout test read_table applies
    from .io.batches import table_columns

    schema = pq.read_schema(path)
    if is_long_layout(schema.names):
        return None
    time_name, names = table_columns(
        path, time_column=options.time_column, exclude=options.exclude
    )
    if time_name is not None:
        kind = schema.field(time_name).type
        if not (
            pat.is_integer(kind) or pat.is_floating(kind) or pat.is_timestamp(kind)
        ):
            return None
    return time_name, names


def _partition_blocks(
    path: str, detector: Any, metadata: dict, options: Any, ignore_extra: bool
) -> Iterator[_Block]:
    """The model's variables of one partition, in blocks of
    ``options.batch_rows`` rows where the file allows (:func:`_batch_columns`),
    else as one block: a worker's memory is one block, not one partition."""
    columns = _batch_columns(path, options)
    if columns is None:
        table = _read_partition(path, options)
        present = _model_columns(
            detector, metadata, table.data.columns, ignore_extra, table.source
        )
        status = None
        if table.status is not None:
            columns = list(table.data.columns)
            status = table.status[:, [columns.index(c) for c in present]]
        yield _Block(table.data[present], table.time, table.time_name, status)
        return
    from .io.batches import iter_timed_batches

    system_memory_pool()
    time_name, names = columns
    present = _model_columns(detector, metadata, names, ignore_extra, path)
    index = [names.index(c) for c in present]
    for _, values, time in iter_timed_batches(
        path,
        batch_rows=options.batch_rows,
        time_column=options.time_column,
        exclude=options.exclude,
        nan_policy=options.nan_policy,
    ):
        yield _Block(
            pd.DataFrame(values[:, index], columns=present),
            None if time is None else time.reset_index(drop=True),
            time_name,
        )


def system_memory_pool() -> None:
    """Let pyarrow allocate with the system allocator in this process.

    pyarrow's default pool (jemalloc or mimalloc) keeps the pages of freed
    buffers for reuse, so a worker that reads partition after partition grows.
    Measured (`VmHWM` of a scoring worker, 10 M x 52 benchmark): 967 MB with the
    default pool, 924 MB with this switch at the first read, 741 MB with
    ``ARROW_DEFAULT_MEMORY_POOL=system`` in the worker's environment from its
    start (set it when starting ``dask worker``); 1 138 MB at 100 M rows with the
    switch. Called by every task that reads a partition; a no-op once set.
    """
    import pyarrow as pa

    if pa.default_memory_pool().backend_name != "system":
        pa.set_memory_pool(pa.system_memory_pool())


def _read_partition(path: str, options: Any) -> Any:
    system_memory_pool()
    return options.read(path)


def _write_atomic(frame: pd.DataFrame, path: Path) -> None:
    from .io import write_atomic

    write_atomic(path, lambda temporary: frame.to_parquet(temporary, index=False))


def _write_frames(frames: Iterator[pd.DataFrame], path: Path) -> None:
    """Write consecutive frames as one Parquet file (a row group each), replacing
    ``path`` only when complete; the frames are made while writing."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from .io import write_atomic

    def write(temporary: Path) -> None:
        writer = schema = None
        try:
            for frame in frames:
                table = pa.Table.from_pandas(frame, schema=schema, preserve_index=False)
                if writer is None:
                    schema = table.schema
                    writer = pq.ParquetWriter(temporary, schema)
                writer.write_table(table)
        finally:
            if writer is not None:
                writer.close()
        if writer is None:  # _partition_blocks yields at least one block
            raise DataError(f"{path}: nothing to write.")

    write_atomic(path, write)


@dataclass
class _Trace:
    """What a partition's outcome needs of its results, gathered block by block."""

    alarm: list[np.ndarray] = field(default_factory=list)
    severity: list[np.ndarray] = field(default_factory=list)
    exceed: dict[str, list[np.ndarray]] = field(default_factory=dict)
    time: list[np.ndarray] = field(default_factory=list)
    rule: str = ""
    threshold: str = ""

    def add(self, result: Any, time: pd.Series | None) -> None:
        self.alarm.append(np.asarray(result.alarm, dtype=bool))
        # rows not scored have NaN severity: no peak (as faultwatch monitor)
        self.severity.append(np.nan_to_num(np.asarray(result.severity, dtype=float)))
        for key, value in result.exceed.items():
            self.exceed.setdefault(key, []).append(np.asarray(value, dtype=bool))
        if time is not None:
            self.time.append(time.to_numpy())
        self.rule, self.threshold = str(result.rule), str(result.threshold)

    def outcome(self) -> _PartOutcome:
        from .alarms import alarm_run_peaks, alarm_runs

        alarm = np.concatenate(self.alarm)
        starts, ends = (a.astype(np.int64) for a in alarm_runs(alarm))
        peaks, peak_rows = alarm_run_peaks(np.concatenate(self.severity), starts, ends)
        times = None
        first = last = None
        if self.time:
            values = np.concatenate(self.time)
            if values.size:
                first, last = values[0], values[-1]
                times = np.column_stack([values[starts], values[ends - 1]])
        return _PartOutcome(
            rows=int(alarm.size),
            alarms=int(alarm.sum()),
            exceed={k: int(np.concatenate(v).sum()) for k, v in self.exceed.items()},
            runs=np.column_stack([starts, ends]),
            peaks=peaks,
            peak_rows=peak_rows,
            first_time=first,
            last_time=last,
            times=times,
            rule=self.rule,
            threshold=self.threshold,
        )


def _score_chained(
    path: str,
    detector: Any,
    metadata: dict,
    state: Any,
    target: str,
    options: Any,
    ignore_extra: bool,
    scoring: dict[str, Any],
) -> tuple[Any, _PartOutcome]:
    """Score one partition block by block with
    :func:`faultwatch.scoring.score_table` continuing ``state`` (a
    :class:`~faultwatch.scoring.ScoringState`); write it; return the new state.

    ``scoring`` holds the ``reference``, ``max_gap`` and ``operating`` of
    ``score_table``."""
    from .scoring import score_table

    trace = _Trace()

    def frames() -> Iterator[pd.DataFrame]:
        nonlocal state
        for block in _partition_blocks(path, detector, metadata, options, ignore_extra):
            scored = score_table(
                detector,
                block.data,
                time=block.time,
                time_name=block.time_name,
                status=block.status,
                state=state,
                **scoring,
            )
            state = scored.state
            trace.add(scored.result, block.time)
            yield scored.frame

    _write_frames(frames(), Path(target))
    return state, trace.outcome()


def _join_events(outcomes: list[_PartOutcome], offsets: list[int]) -> pd.DataFrame:
    """Alarm runs of all partitions as one event table (runs that meet at a
    partition boundary are one event)."""
    rows: list[dict[str, Any]] = []
    for outcome, offset in zip(outcomes, offsets, strict=True):
        times = outcome.times
        for i, ((start, end), peak, peak_row) in enumerate(
            zip(
                outcome.runs.tolist(),
                outcome.peaks.tolist(),
                outcome.peak_rows.tolist(),
                strict=True,
            )
        ):
            event = {
                "start": start + offset,
                "end": end + offset,
                "start_time": None if times is None else times[i, 0],
                "end_time": None if times is None else times[i, 1],
                "peak": peak,
                "peak_row": peak_row + offset,
            }
            if rows and rows[-1]["end"] == event["start"]:
                last = rows[-1]
                last["end"] = event["end"]
                last["end_time"] = event["end_time"]
                if event["peak"] > last["peak"]:
                    last["peak"], last["peak_row"] = event["peak"], event["peak_row"]
            else:
                rows.append(event)
    columns = ["start", "end", "start_time", "end_time", "peak", "peak_row"]
    return pd.DataFrame(rows, columns=columns)


def _check_time_order(parts: list[Partition], outcomes: list[_PartOutcome]) -> None:
    previous: Any = None
    for part, outcome in zip(parts, outcomes, strict=True):
        if outcome.first_time is None:
            continue
        try:
            backwards = previous is not None and outcome.first_time <= previous
        except TypeError:
            return  # not comparable (e.g. text): nothing to check
        if backwards:
            raise DataError(
                f"{part.path}: time goes backwards at the start of this partition "
                f"({outcome.first_time} after {previous}); the partitions in path "
                "order must form one series."
            )
        previous = outcome.last_time


def score_partitions(
    model: Any,
    source: str | Path | Sequence[str | Path] | Sequence[Partition],
    output: str | Path,
    *,
    client: Any = None,
    threshold: str | None = None,
    window: int | None = None,
    adaptive_confidence: float | None = None,
    alarm_rule: str | None = None,
    time_column: str | None = "auto",
    exclude: Sequence[str] = (),
    nan_policy: str = "error",
    non_numeric: str = "error",
    sep: str | None = None,
    ignore_extra: bool = False,
    max_gap: float | None = None,
    batch_rows: int = 32768,
) -> ScoreReport:
    """Score partitioned data with a saved model; one Parquet file per partition.

    The partitions (in :func:`find_partitions` order) are one series: the
    output equals ``faultwatch monitor`` on their concatenation (the same rows,
    columns and numbers: every block is scored by
    :func:`faultwatch.scoring.score_table` with the state carried).

    Parameters
    ----------
    model : SavedModel, Detector, or a path to a model file
    source : path, glob, directory, or a list of them
    output : str or Path
        Directory to write: ``part-00000.parquet``, ... (one per partition, in
        order), ``events.csv`` and ``_manifest.json``. It appears only when
        complete (written as a hidden temporary directory, then renamed); an
        earlier output directory there is replaced.
    client : distributed.Client, optional
    threshold, window, adaptive_confidence, alarm_rule
        Scoring-time parameters of the detector (as ``faultwatch monitor``).
    time_column, exclude, nan_policy, non_numeric, sep, ignore_extra
        How each partition is read (:func:`faultwatch.io.read_table`);
        ``nan_policy="ffill"`` would fill across partition starts differently
        from one process and is refused.
    batch_rows : int, default 32768
        Rows a task holds at once: a Parquet partition is read, scored and
        written in blocks of this many rows (its row groups read one at a time),
        so a worker's memory does not grow with the partition's size. CSV
        partitions, text time columns and ``nan_policy``/``non_numeric`` other
        than ``"error"``/``"drop"`` are read whole (as ``faultwatch monitor``
        reads them).
    max_gap : float, optional
        A step in time longer than this restarts the detector and is a
        data-quality gap (default: the model's data-quality reference's). Each
        partition is scored by :func:`faultwatch.scoring.score_table`, so the
        rows carry ``n_missing``, ``status`` and, for a model fitted by
        ``faultwatch fit``, the ``dq_*`` and ``quality`` columns, as
        ``faultwatch monitor`` writes them; ``nan_policy="score"`` and
        ``non_numeric="status"`` score rows with missing values and status
        words.

    Returns
    -------
    ScoreReport

    Raises
    ------
    DataError
        Bad data (named by partition, column and row), a model with de-noising,
        time going backwards between partitions.
    FaultwatchError
        The Dask job failed (workers died too often); nothing is left at
        ``output``.
    """
    from .io import SavedModel, load_model
    from .scoring import gap_limit, model_operating, model_reference

    if isinstance(model, str | Path):
        model = load_model(model)
    saved = model if isinstance(model, SavedModel) else SavedModel(monitor=model)
    if saved.denoiser is not None:
        raise DataError(
            "Models with wavelet de-noising are scored in one process (the causal "
            "de-noiser's buffer is not carried across partitions); run "
            "'faultwatch monitor' without --engine dask."
        )
    if nan_policy == "ffill":
        raise DataError(
            "--nan-policy ffill fills across partition starts; with --engine dask "
            "use error or drop."
        )
    detector = saved.monitor.with_params(
        threshold=threshold,
        window=window,
        adaptive_confidence=adaptive_confidence,
        alarm_rule=alarm_rule,
    )
    metadata = saved.metadata or {}
    reference = model_reference(saved, max_gap=max_gap)
    scoring = {
        "reference": reference,
        "max_gap": gap_limit(reference, max_gap),
        "operating": model_operating(saved),
    }
    parts = _as_partitions(source)
    options = _read_options(
        time_column=time_column,
        exclude=tuple(exclude),
        nan_policy=nan_policy,
        non_numeric=non_numeric,
        sep=sep,
        batch_rows=batch_rows,
    )
    output = Path(output)
    from .io import publish_dir, staging_dir

    temporary = staging_dir(output, MANIFEST)
    targets = [str(temporary / f"part-{k:05d}.parquet") for k in range(len(parts))]
    # rows scored apart (fixed limits) and nothing carried by the data-quality
    # check: the partitions are independent tasks; else one chain of tasks
    independent = (
        detector.rows_independent
        and detector.get_params().get("threshold", "fixed") == "fixed"
        and reference is None
    )
    try:
        outcomes = _score_all(
            parts,
            detector,
            metadata,
            targets,
            options,
            ignore_extra,
            scoring,
            client,
            chained=not independent,
        )
        for scratch in temporary.glob(".*"):  # scratch and half-written files
            scratch.unlink()
        _check_time_order(parts, outcomes)
        offsets = list(np.cumsum([0] + [o.rows for o in outcomes[:-1]]))
        events = _join_events(outcomes, [int(o) for o in offsets])
        events.to_csv(temporary / "events.csv", index=False)
        part_rows = [
            {
                "source": p.path,
                "file": Path(t).name,
                "rows": o.rows,
                "first_row": int(off),
            }
            for p, t, o, off in zip(parts, targets, outcomes, offsets, strict=True)
        ]
        report = ScoreReport(
            output=output,
            rows=int(sum(o.rows for o in outcomes)),
            alarms=int(sum(o.alarms for o in outcomes)),
            exceed={
                k: int(sum(o.exceed[k] for o in outcomes)) for k in outcomes[0].exceed
            },
            events=events,
            parts=part_rows,
            rule=outcomes[0].rule,
            threshold=outcomes[0].threshold,
        )
        manifest = {
            "format": "faultwatch-scores",
            "model": detector.kind,
            "fingerprint": detector.fingerprint(),
            "rows": report.rows,
            "alarms": report.alarms,
            "exceed": report.exceed,
            "events": len(events),
            "rule": report.rule,
            "threshold": report.threshold,
            "parts": part_rows,
        }
        (temporary / MANIFEST).write_text(json.dumps(manifest, indent=1))
        publish_dir(temporary, output)
    except BaseException:
        shutil.rmtree(temporary, ignore_errors=True)
        raise
    return report


def _score_all(
    parts: list[Partition],
    detector: Any,
    metadata: dict,
    targets: list[str],
    options: Any,
    ignore_extra: bool,
    scoring: dict[str, Any],
    client: Any,
    *,
    chained: bool,
) -> list[_PartOutcome]:
    """Score every partition: ``chained``, partition k continues partition
    k-1's :class:`~faultwatch.scoring.ScoringState` (a chain of tasks); else
    every partition starts afresh (independent tasks, in parallel)."""
    task = dask.delayed(_score_chained, nout=2, pure=False)
    model = dask.delayed(detector, pure=True)
    state: Any = None
    outcomes = []
    for part, target in zip(parts, targets, strict=True):
        carried, outcome = task(
            part.path, model, metadata, state, target, options, ignore_extra, scoring
        )
        if chained:
            state = carried
        outcomes.append(outcome)
    return list(compute(*outcomes, client=client, collect=True))


def evaluate_dask(detector: Any, X: Any, *, client: Any = None) -> Any:
    """Score a dask DataFrame (or a 2-D dask array) partition after partition.

    The partitions are one series: partition ``k`` continues the detector state
    of partition ``k - 1`` (a chain of tasks), so the result equals
    ``detector.evaluate`` on the whole series.

    Parameters
    ----------
    detector : Detector
        Fitted.
    X : dask.dataframe.DataFrame or dask.array.Array
        The model's variables.
    client : distributed.Client, optional
        Unused until computed (kept for symmetry); the result is lazy.

    Returns
    -------
    dask.dataframe.DataFrame
        ``Result.to_frame()`` of each partition, lazily.
    """
    import dask.dataframe as dd

    detector.check_fitted()
    names = list(detector.variables_)
    if hasattr(X, "columns"):
        blocks = list(X.to_delayed())
    elif getattr(X, "ndim", 0) == 2:
        blocks = list(X.rechunk({1: -1}).to_delayed().ravel())
    else:
        raise DataError(
            f"evaluate_dask takes a dask DataFrame or 2-D dask array; got "
            f"{type(X).__name__}."
        )
    task = dask.delayed(_evaluate_block, nout=2, pure=True)
    model = dask.delayed(detector, pure=True)
    state: Any = None
    frames = []
    for block in blocks:
        frame, state = task(block, model, names, state)
        frames.append(frame)
    return dd.from_delayed(frames, meta=_meta(detector, names), verify_meta=False)


def _meta(detector: Any, names: list[str]) -> pd.DataFrame | None:
    """The empty output frame (None: Dask computes the first partition for it)."""
    try:
        empty = pd.DataFrame(np.zeros((0, len(names))), columns=names)
        return detector.evaluate(empty).to_frame()
    except FaultwatchError:
        return None


def _evaluate_block(
    block: Any, detector: Any, names: list[str], state: Any
) -> tuple[pd.DataFrame, Any]:
    data = (
        block if isinstance(block, pd.DataFrame) else pd.DataFrame(block, columns=names)
    )
    result = detector.evaluate(data[names], state=state)
    frame = result.to_frame()
    frame.index = data.index
    return frame, result.state
