"""Reading plant data (CSV, Parquet, Excel) and saving models (JSON, never pickle).

Tables are validated here, once, for every reader of plant data: the in-memory
:func:`read_table`, the out-of-core reader of :mod:`faultwatch.io.batches` and
the live line parser of :mod:`faultwatch.watch` all resolve their columns with
:func:`resolve_columns` and check their cells with :func:`check_block` (non-numeric
text such as "I/O Timeout", inf, missing values, a time that is not a time or goes
backwards). :func:`check_block` only reports; each caller decides: ``read_table``
and the out-of-core reader stop at the first problem with a message naming the
file, the column and the row, the watcher records each bad row and skips it.

CSV files may be separated by ``,``, ``;`` or tabs (sniffed from the first lines,
:func:`sniff_separator`, unless a separator is given) and may write numbers with a
decimal comma (:func:`sniff_decimal`). pandas, pyarrow and openpyxl do the reading;
this package adds the checks plants need: the time column (``time``,
``timestamp``, ``datetime``, ``date`` + ``time``; common formats,
:func:`sniff_time_format`; time zones kept), the long ``(tag, time, value)``
layout pivoted to one column per tag, historian status words (:data:`STATUS_WORDS`)
counted per tag, duplicated times and gaps in the time axis (:class:`ReadReport`).

The modules, lowest first: :mod:`~faultwatch.io.times` (the time column),
:mod:`~faultwatch.io.dialect` (CSV separator and decimal mark),
:mod:`~faultwatch.io.layout` (the long layout), :mod:`~faultwatch.io.checks`
(the cell checks), :mod:`~faultwatch.io.columns` (time, variables, a model's
columns), :mod:`~faultwatch.io.tables` (reading and writing tables),
:mod:`~faultwatch.io.silent` (dead, frozen and mostly empty tags),
:mod:`~faultwatch.io.outages` (training rows with empty cells, split into runs),
:mod:`~faultwatch.io.models` (model files) and :mod:`~faultwatch.io.outputs`
(atomic files and directories). Import the names from here, except those of
:mod:`~faultwatch.io.batches` (reading a table in batches, fitting PCA out of
core), which needs the detectors and is imported from there.

May import: the modules of :mod:`faultwatch.io`.
"""

from __future__ import annotations

from .checks import (
    NAN_POLICIES,
    NON_NUMERIC_POLICIES,
    READ_TABLE_HINTS,
    REASONS,
    STATUS_WORDS,
    BlockCheck,
    Problem,
    TimeMark,
    check_block,
    is_status_word,
)
from .columns import (
    LABEL_COLUMN_CANDIDATES,
    TableColumns,
    model_columns,
    resolve_columns,
)
from .dialect import (
    SEPARATORS,
    comma_decimals,
    csv_dialect,
    csv_separator,
    sniff_decimal,
    sniff_separator,
    sure_csv_dialect,
)
from .layout import is_long_layout
from .models import (
    MODEL_FORMAT,
    MODEL_FORMAT_VERSION,
    SavedModel,
    load_model,
    load_model_file,
    model_checksum,
    save_model,
    save_model_file,
)
from .outages import CompleteRuns, complete_runs
from .outputs import publish_dir, staging_dir, write_atomic
from .silent import MOSTLY_EMPTY_SHARE, SilentTags, find_silent_tags
from .tables import (
    LAYOUTS,
    ReadOptions,
    ReadReport,
    Table,
    read_table,
    table_header,
    write_table,
)
from .times import TIME_COLUMN_CANDIDATES, TIME_FORMATS, sniff_time_format, time_stamps

__all__ = [
    "LABEL_COLUMN_CANDIDATES",
    "LAYOUTS",
    "MODEL_FORMAT",
    "MODEL_FORMAT_VERSION",
    "MOSTLY_EMPTY_SHARE",
    "NAN_POLICIES",
    "NON_NUMERIC_POLICIES",
    "READ_TABLE_HINTS",
    "REASONS",
    "SEPARATORS",
    "STATUS_WORDS",
    "TIME_COLUMN_CANDIDATES",
    "TIME_FORMATS",
    "BlockCheck",
    "CompleteRuns",
    "Problem",
    "ReadOptions",
    "ReadReport",
    "SavedModel",
    "SilentTags",
    "Table",
    "TableColumns",
    "TimeMark",
    "check_block",
    "comma_decimals",
    "complete_runs",
    "csv_dialect",
    "csv_separator",
    "find_silent_tags",
    "is_long_layout",
    "is_status_word",
    "load_model",
    "load_model_file",
    "model_checksum",
    "model_columns",
    "publish_dir",
    "read_table",
    "resolve_columns",
    "save_model",
    "save_model_file",
    "sniff_decimal",
    "sniff_separator",
    "sniff_time_format",
    "staging_dir",
    "sure_csv_dialect",
    "table_header",
    "time_stamps",
    "write_atomic",
    "write_table",
]
