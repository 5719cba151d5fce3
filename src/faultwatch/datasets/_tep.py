"""The Tennessee Eastman process (TEP) data of Russell, Chiang and Braatz.

The 44 files ``d00.dat`` .. ``d21.dat`` (training) and ``d00_te.dat`` ..
``d21_te.dat`` (testing) are vendored, unchanged in value, as one compressed
NumPy archive (``data/tep_braatz.npz``). Its provenance, checksums and licences
are in ``data/TEP_PROVENANCE.md``; the conventions are in ``docs/data/tep.md``.

May import: NumPy, pandas, :mod:`faultwatch.exceptions` (the vendored archive is
read through :mod:`importlib.resources`).
"""

from __future__ import annotations

import functools
import hashlib
import operator
from collections.abc import Iterable
from importlib import resources
from pathlib import Path
from types import MappingProxyType
from typing import Final

import numpy as np
import pandas as pd

from ..exceptions import DataError

__all__ = [
    "TEP_FAULTS",
    "TEP_N_SAMPLES",
    "TEP_ONSET",
    "TEP_SAMPLING_MINUTES",
    "TEP_SPLITS",
    "TEP_VARIABLES",
    "TEP_VARIABLE_DESCRIPTIONS",
    "load_tep",
    "tep_fault_mask",
]

_DATA_FILE: Final = "tep_braatz.npz"
_FORMAT_VERSION: Final = 1

#: The two splits of the Braatz data: ``"train"`` (``dNN.dat``) and
#: ``"test"`` (``dNN_te.dat``).
TEP_SPLITS: Final = ("train", "test")

#: Column names, in file order: the 41 measurements XMEAS(1)..XMEAS(41), then
#: the 11 manipulated variables XMV(1)..XMV(11).
TEP_VARIABLES: Final = tuple(
    [f"xmeas_{i:02d}" for i in range(1, 42)] + [f"xmv_{i:02d}" for i in range(1, 12)]
)

_DESCRIPTIONS = (
    "A feed (stream 1) [kscmh]",
    "D feed (stream 2) [kg/h]",
    "E feed (stream 3) [kg/h]",
    "A and C feed (stream 4) [kscmh]",
    "Recycle flow (stream 8) [kscmh]",
    "Reactor feed rate (stream 6) [kscmh]",
    "Reactor pressure [kPa gauge]",
    "Reactor level [%]",
    "Reactor temperature [deg C]",
    "Purge rate (stream 9) [kscmh]",
    "Product separator temperature [deg C]",
    "Product separator level [%]",
    "Product separator pressure [kPa gauge]",
    "Product separator underflow (stream 10) [m3/h]",
    "Stripper level [%]",
    "Stripper pressure [kPa gauge]",
    "Stripper underflow (stream 11) [m3/h]",
    "Stripper temperature [deg C]",
    "Stripper steam flow [kg/h]",
    "Compressor work [kW]",
    "Reactor cooling water outlet temperature [deg C]",
    "Separator cooling water outlet temperature [deg C]",
    *(f"Reactor feed analysis (stream 6), component {c} [mol %]" for c in "ABCDEF"),
    *(f"Purge gas analysis (stream 9), component {c} [mol %]" for c in "ABCDEFGH"),
    *(f"Product analysis (stream 11), component {c} [mol %]" for c in "DEFGH"),
    "D feed flow valve (stream 2) [%]",
    "E feed flow valve (stream 3) [%]",
    "A feed flow valve (stream 1) [%]",
    "A and C feed flow valve (stream 4) [%]",
    "Compressor recycle valve [%]",
    "Purge valve (stream 9) [%]",
    "Separator pot liquid flow valve (stream 10) [%]",
    "Stripper liquid product flow valve (stream 11) [%]",
    "Stripper steam valve [%]",
    "Reactor cooling water flow valve [%]",
    "Condenser cooling water flow valve [%]",
)

#: What each column measures, with its unit (Downs and Vogel 1993, as listed in
#: the ``teprob.f`` header of the Braatz distribution).
TEP_VARIABLE_DESCRIPTIONS: Final = MappingProxyType(
    dict(zip(TEP_VARIABLES, _DESCRIPTIONS, strict=True))
)

#: The process disturbance simulated in each file number (0 = normal operation).
TEP_FAULTS: Final = MappingProxyType(
    {
        0: "Normal operation (no fault)",
        1: "A/C feed ratio, B composition constant (stream 4): step",
        2: "B composition, A/C ratio constant (stream 4): step",
        3: "D feed temperature (stream 2): step",
        4: "Reactor cooling water inlet temperature: step",
        5: "Condenser cooling water inlet temperature: step",
        6: "A feed loss (stream 1): step",
        7: "C header pressure loss, reduced availability (stream 4): step",
        8: "A, B, C feed composition (stream 4): random variation",
        9: "D feed temperature (stream 2): random variation",
        10: "C feed temperature (stream 4): random variation",
        11: "Reactor cooling water inlet temperature: random variation",
        12: "Condenser cooling water inlet temperature: random variation",
        13: "Reaction kinetics: slow drift",
        14: "Reactor cooling water valve: sticking",
        15: "Condenser cooling water valve: sticking",
        16: "Unknown",
        17: "Unknown",
        18: "Unknown",
        19: "Unknown",
        20: "Unknown",
        21: "Valve for stream 4 fixed at its steady-state position",
    }
)

#: Rows per file: ``d00.dat`` has 500, the other training files 480, every
#: test file 960. Keyed by ``(fault, split)``.
TEP_N_SAMPLES: Final = MappingProxyType(
    {
        (fault, split): (960 if split == "test" else 500 if fault == 0 else 480)
        for fault in range(22)
        for split in TEP_SPLITS
    }
)

#: Number of fault-free samples before the fault, per split. In a test file the
#: fault is introduced after sample 160 (8 h), so samples 161..960 (1-based) are
#: faulty; every row of a training fault file ``dNN.dat`` (NN >= 1) is faulty.
#: With the 1-based ``sample`` index of :func:`load_tep`, the faulty rows are
#: ``df.index > TEP_ONSET[split]``; as a 0-based row position it is the first
#: faulty row. Fault 0 has no fault at all (see :func:`tep_fault_mask`).
TEP_ONSET: Final = MappingProxyType({"train": 0, "test": 160})

#: Sampling interval of every file, in minutes.
TEP_SAMPLING_MINUTES: Final = 3


def _check_fault(fault: object) -> int:
    if isinstance(fault, bool) or not isinstance(fault, int | np.integer):
        raise TypeError(
            f"fault must be an integer from 0 to 21; got {fault!r} of type "
            f"{type(fault).__name__}. Pass e.g. load_tep(1, 'test')."
        )
    number = operator.index(fault)
    if not 0 <= number <= 21:
        raise DataError(
            f"fault must lie in 0..21 (0 is normal operation, 1..21 the Braatz "
            f"fault files d01..d21); got {number}."
        )
    return number


def _check_split(split: object) -> str:
    if split not in TEP_SPLITS:
        raise DataError(
            f"split must be 'train' (the dNN.dat files) or 'test' (the dNN_te.dat "
            f"files); got {split!r}."
        )
    return str(split)


def _key(fault: int, split: str) -> str:
    return f"{split}_{fault:02d}"


@functools.cache
def _arrays() -> MappingProxyType[str, np.ndarray]:
    """Read the vendored archive once; the arrays are cached read-only."""
    source = resources.files("faultwatch.datasets").joinpath("data", _DATA_FILE)
    try:
        with resources.as_file(source) as path, np.load(path) as archive:
            arrays = {name: archive[name] for name in archive.files}
    except FileNotFoundError:
        raise DataError(
            f"The vendored Tennessee Eastman file faultwatch/datasets/data/"
            f"{_DATA_FILE} is missing from this installation. Reinstall "
            "faultwatch (the wheel ships it) or rebuild it from the Braatz .dat "
            "files as described in TEP_PROVENANCE.md."
        ) from None
    version = int(arrays.pop("format_version", -1))
    if version != _FORMAT_VERSION:
        raise DataError(
            f"{_DATA_FILE} has format version {version}; this faultwatch reads "
            f"version {_FORMAT_VERSION}. Reinstall faultwatch."
        )
    columns = tuple(str(name) for name in arrays.pop("columns", ()))
    if columns != TEP_VARIABLES:
        raise DataError(
            f"{_DATA_FILE} does not hold the 52 Tennessee Eastman columns in the "
            "expected order; it is damaged or of another origin. Reinstall faultwatch."
        )
    for array in arrays.values():
        array.flags.writeable = False
    return MappingProxyType(arrays)


def load_tep(fault: int, split: str) -> pd.DataFrame:
    """Load one Tennessee Eastman file of the Braatz benchmark.

    Parameters
    ----------
    fault : int
        File number, 0 to 21: 0 is normal operation (``d00``), 1..21 are the
        fault runs ``d01``..``d21`` (see :data:`TEP_FAULTS`).
    split : {"train", "test"}
        ``"train"`` reads ``dNN.dat`` (500 rows for fault 0, 480 otherwise);
        ``"test"`` reads ``dNN_te.dat`` (960 rows).

    Returns
    -------
    pandas.DataFrame of shape (n_samples, 52)
        Columns :data:`TEP_VARIABLES` (``xmeas_01``..``xmeas_41``, then
        ``xmv_01``..``xmv_11``), float64, exactly the values printed in the
        files. The index, named ``"sample"``, counts samples from 1; samples
        are 3 minutes apart. ``d00.dat``, stored transposed (52 x 500) in the
        original distribution, is returned in the same orientation as the
        other files. Each call returns a new frame, safe to modify.

    Raises
    ------
    DataError
        If ``fault`` is outside 0..21 or ``split`` is not "train" or "test".
    TypeError
        If ``fault`` is not an integer.

    See Also
    --------
    tep_fault_mask : which rows of a file are faulty.

    Notes
    -----
    The data were generated by Russell, Chiang and Braatz with the closed-loop
    simulator of the Downs and Vogel process [1]_, [2]_. Each run was seeded
    differently, so a training and a test file of the same fault are distinct
    realisations. In a test file the fault starts after sample 160 (8 h of
    48 h); a training fault file holds only the 480 samples (24 h) recorded
    after the fault was introduced. ``d00.dat`` holds 500 normal samples (25 h).

    References
    ----------
    .. [1] E. L. Russell, L. H. Chiang and R. D. Braatz, "Fault detection in
       industrial processes using canonical variate analysis and dynamic
       principal component analysis", Chemometrics and Intelligent Laboratory
       Systems 51 (2000) 81-93.
    .. [2] J. J. Downs and E. F. Vogel, "A plant-wide industrial process control
       problem", Computers and Chemical Engineering 17 (1993) 245-255.

    Examples
    --------
    >>> from faultwatch.datasets import load_tep, tep_fault_mask
    >>> train = load_tep(0, "train")
    >>> train.shape
    (500, 52)
    >>> test = load_tep(1, "test")
    >>> int(tep_fault_mask(1, "test").sum())
    800
    >>> int(test.index[tep_fault_mask(1, "test")][0])
    161
    """
    number = _check_fault(fault)
    name = _check_split(split)
    values = _arrays()[_key(number, name)]
    index = pd.RangeIndex(1, values.shape[0] + 1, name="sample")
    return pd.DataFrame(values, index=index, columns=list(TEP_VARIABLES), copy=True)


def tep_fault_mask(fault: int, split: str) -> np.ndarray:
    """Return which rows of a Tennessee Eastman file are under the fault.

    Parameters
    ----------
    fault : int
        File number, 0 to 21 (as for :func:`load_tep`).
    split : {"train", "test"}
        Which file of that number.

    Returns
    -------
    ndarray of shape (n_samples,), dtype bool
        ``True`` where the fault is active: rows after :data:`TEP_ONSET` for a
        fault file (samples 161..960 of a test file, every row of a training
        fault file); all ``False`` for fault 0, whose files are normal.

    Raises
    ------
    DataError
        If ``fault`` is outside 0..21 or ``split`` is not "train" or "test".
    TypeError
        If ``fault`` is not an integer.

    Examples
    --------
    >>> from faultwatch.datasets import tep_fault_mask
    >>> mask = tep_fault_mask(4, "test")
    >>> bool(mask[159]), bool(mask[160])
    (False, True)
    >>> bool(tep_fault_mask(0, "test").any())
    False
    """
    number = _check_fault(fault)
    name = _check_split(split)
    mask = np.zeros(TEP_N_SAMPLES[(number, name)], dtype=bool)
    if number != 0:
        mask[TEP_ONSET[name] :] = True
    return mask


def _read_dat(path: Path, *, transposed: bool) -> np.ndarray:
    """Parse one Braatz ``.dat`` text file into an (n_samples, 52) array."""
    values = np.loadtxt(path, dtype=np.float64)
    if transposed:
        values = values.T
    if values.ndim != 2 or values.shape[1] != len(TEP_VARIABLES):
        raise DataError(
            f"{path.name} has shape {values.shape}; expected (n_samples, 52) "
            f"{'after transposing' if transposed else ''}. Is it a Braatz TEP file?"
        )
    return values


def _build_archive(
    source_dir: str | Path,
    destination: str | Path,
    faults: Iterable[int] = range(22),
) -> dict[str, str]:
    """Convert the Braatz ``.dat`` files into the vendored ``.npz`` archive.

    Maintainer tool, not public API: used once to create
    ``data/tep_braatz.npz`` from the files in ``bibmon/tennessee_eastman/``
    (see ``data/TEP_PROVENANCE.md``). Values are stored as float64, so the
    archive reproduces ``np.loadtxt`` of each file bit for bit.

    Returns
    -------
    dict
        SHA-256 of every source file read, keyed by file name.
    """
    source = Path(source_dir)
    arrays: dict[str, np.ndarray] = {}
    checksums: dict[str, str] = {}
    for fault in faults:
        number = _check_fault(fault)
        for split in TEP_SPLITS:
            file_name = f"d{number:02d}{'_te' if split == 'test' else ''}.dat"
            path = source / file_name
            checksums[file_name] = hashlib.sha256(path.read_bytes()).hexdigest()
            # d00.dat alone is stored as 52 rows x 500 columns.
            values = _read_dat(path, transposed=(split == "train" and number == 0))
            expected = TEP_N_SAMPLES[(number, split)]
            if values.shape[0] != expected:
                raise DataError(
                    f"{file_name} has {values.shape[0]} samples; the Braatz file "
                    f"has {expected}. Use the unmodified distribution files."
                )
            # Column-major storage compresses about 12 % better.
            arrays[_key(number, split)] = np.asfortranarray(values)
    np.savez_compressed(
        destination,
        format_version=np.array(_FORMAT_VERSION),
        columns=np.array(TEP_VARIABLES),
        **arrays,
    )
    return checksums
