"""Published per-fault detection rates on the Braatz Tennessee Eastman data.

Only numbers read in a stored public text are recorded here, each with the
address it was read at. A table that could not be obtained is listed with
``"obtained": False`` and empty ``"values"``, never filled from memory: a
comparison against it is then skipped, not faked.

Conventions for ``"values"``: ``{statistic: {fault: detection_rate}}`` with
the detection rate as a fraction in [0, 1] of the faulty test samples
(161..960 of ``dNN_te.dat``) that alarm. A source that reports missed-detection
rates is stored as ``1 - rate`` and says so in ``"reported_as"``.

Status (searched for this release; see ``"search_notes"``): neither table was
found in a stored public text, so no published number is recorded yet.

May import: the standard library, :mod:`faultwatch.exceptions`.
"""

from __future__ import annotations

from types import MappingProxyType
from typing import Any, Final

from ..exceptions import DataError

__all__ = ["TEP_PUBLISHED", "published_detection_rates"]

_RUSSELL_2000: dict[str, Any] = {
    "citation": (
        "E. L. Russell, L. H. Chiang and R. D. Braatz, 'Fault detection in "
        "industrial processes using canonical variate analysis and dynamic "
        "principal component analysis', Chemometrics and Intelligent "
        "Laboratory Systems 51 (2000) 81-93, doi:10.1016/S0169-7439(00)00058-7. "
        "Related book, listed with it as a source: E. L. Russell, L. H. Chiang "
        "and R. D. Braatz, Data-driven Methods for Fault Detection and "
        "Diagnosis in Chemical Processes, Springer, London, 2000, "
        "doi:10.1007/978-1-4471-0409-4."
    ),
    "table": None,
    "statistics": (
        "pca_t2",
        "pca_q",
        "dpca_t2",
        "dpca_q",
        "cva_t2s",
        "cva_t2r",
        "cva_q",
    ),
    "reported_as": "missed detection rate",
    "settings": None,
    "values": {},
    "obtained": False,
    "found_at": None,
    "search_notes": (
        "Not obtained. About 33 searches in all (both sources) of the stored "
        "pages, code, docs and repository-text corpora (paper title, the "
        "table caption 'missed detection rates for the testing set', "
        "statistic names, citation strings) found citations of the paper but "
        "no copy of its text or of its detection table. The Braatz "
        "distribution README (github.com/camaramm/tennessee-eastman-profBraatz, "
        "readme.txt and README.md) was read: it documents the files and the "
        "variable order, not detection rates."
    ),
}

_YIN_2012: dict[str, Any] = {
    "citation": (
        "S. Yin, S. X. Ding, A. Haghani, H. Hao and P. Zhang, 'A comparison "
        "study of basic data-driven fault diagnosis and process monitoring "
        "methods on the benchmark Tennessee Eastman process', Journal of "
        "Process Control 22 (2012) 1567-1581, doi:10.1016/j.jprocont.2012.06.009."
    ),
    "table": None,
    "statistics": ("pca_t2", "pca_spe"),
    "reported_as": "fault detection rate",
    "settings": None,
    "values": {},
    "obtained": False,
    "found_at": None,
    "search_notes": (
        "Not obtained. The same searches (about 33) found only citations and "
        "third-party notes that name the per-fault PCA T2/SPE detection-rate "
        "table ('cited by later papers as Table 4') and state, unverified, "
        "that it used 33 variables (XMEAS 1-22 and XMV 1-11) rather than all "
        "52; no stored text reproduces the paper's numbers, components or "
        "confidence level."
    ),
}

#: Published reference tables, keyed by source. Each entry has ``citation``,
#: ``table`` (table/page the numbers came from), ``statistics``,
#: ``reported_as``, ``settings`` (components, lags, confidence, variables),
#: ``values``, ``obtained``, ``found_at`` (address of the stored text read) and
#: ``search_notes``.
TEP_PUBLISHED: Final = MappingProxyType(
    {
        "russell_chiang_braatz_2000": MappingProxyType(_RUSSELL_2000),
        "yin_2012": MappingProxyType(_YIN_2012),
    }
)


def published_detection_rates(source: str, statistic: str) -> dict[int, float]:
    """Return a published per-fault detection-rate column.

    Parameters
    ----------
    source : str
        A key of :data:`TEP_PUBLISHED`, e.g. ``"yin_2012"``.
    statistic : str
        A statistic the source reports, e.g. ``"pca_t2"``.

    Returns
    -------
    dict of int to float
        Detection rate (fraction of faulty test samples alarmed) per fault
        number, for the faults the source tabulates.

    Raises
    ------
    DataError
        If the source or statistic is unknown, or if its numbers were not
        obtained from a stored public text (then the comparison should be
        skipped).

    Examples
    --------
    >>> from faultwatch.datasets.tep_published import published_detection_rates
    >>> published_detection_rates("yin_2012", "pca_t2")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    faultwatch.exceptions.DataError: The pca_t2 column of yin_2012 was not ...
    """
    if source not in TEP_PUBLISHED:
        raise DataError(
            f"Unknown source {source!r}; expected one of {sorted(TEP_PUBLISHED)}."
        )
    entry = TEP_PUBLISHED[source]
    if statistic not in entry["statistics"]:
        raise DataError(
            f"{source} reports no statistic {statistic!r}; expected one of "
            f"{list(entry['statistics'])}."
        )
    column = entry["values"].get(statistic)
    if not entry["obtained"] or not column:
        raise DataError(
            f"The {statistic} column of {source} was not obtained from a stored "
            f"public text, so there is nothing to compare against; skip this "
            f"comparison. Notes: {entry['search_notes']}"
        )
    return dict(column)
