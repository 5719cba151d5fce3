"""Model files: a fitted detector saved as JSON (never pickle), read back checked.

:func:`save_model_file` writes a document with the format name, its version
(:data:`MODEL_FORMAT_VERSION`) and a SHA-256 checksum of its content
(:func:`model_checksum`); :func:`load_model_file` refuses a file of another
format version, damaged or edited by hand. :func:`save_model` and
:func:`load_model` add the detector (found by its ``kind`` in the detector
registry), the de-noiser and what ``fit`` read and decided
(:class:`SavedModel`).

May import: the standard library and :mod:`faultwatch.exceptions` (the package
version, the detector registry :mod:`faultwatch._base` and the de-noisers of
:mod:`faultwatch.wavelets` inside the functions only).
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..exceptions import ModelFileError

__all__ = [
    "MODEL_FORMAT",
    "MODEL_FORMAT_VERSION",
    "SavedModel",
    "load_model",
    "load_model_file",
    "model_checksum",
    "save_model",
    "save_model_file",
]


MODEL_FORMAT = "faultwatch-model"
#: Version 2 adds ``reading`` (what ``fit`` read and decided) and ``checksum``;
#: version 1 files still load.
MODEL_FORMAT_VERSION = 2
_READABLE_MODEL_VERSIONS = (1, 2)


def _check_finite_json(value: Any, where: str = "model") -> None:
    if isinstance(value, float) and not math.isfinite(value):
        raise ModelFileError(f"The model holds a non-finite number at {where}.")
    if isinstance(value, dict):
        for key, item in value.items():
            _check_finite_json(item, f"{where}.{key}")
    elif isinstance(value, list):
        for i, item in enumerate(value):
            _check_finite_json(item, f"{where}[{i}]")


def save_model_file(path: str | Path, kind: str, payload: dict[str, Any]) -> None:
    """Write a model as JSON with the format name and version.

    Parameters
    ----------
    path : str or Path
    kind : str
        The model's class name, used to dispatch on load.
    payload : dict
        JSON-able content (``to_dict()`` of the model plus any metadata).
    """
    from .. import __version__

    document = {
        "format": MODEL_FORMAT,
        "format_version": MODEL_FORMAT_VERSION,
        "faultwatch_version": __version__,
        "kind": kind,
        **payload,
    }
    _check_finite_json(document)
    document["checksum"] = model_checksum(document)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(document, indent=1, allow_nan=False))


def model_checksum(document: dict[str, Any]) -> str:
    """SHA-256 of a model document without its ``checksum`` (canonical JSON)."""
    body = {k: v for k, v in document.items() if k != "checksum"}
    text = json.dumps(body, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return "sha256:" + hashlib.sha256(text.encode()).hexdigest()


def load_model_file(path: str | Path) -> dict[str, Any]:
    """Read a model file, checking its format, version and checksum.

    Version 2 files carry a SHA-256 ``checksum`` of their content, so a file
    damaged or edited by hand is refused; version 1 files (no checksum) load.

    Raises
    ------
    ModelFileError
        If the file is missing, not JSON, not a faultwatch model, of another
        format version, or its checksum does not match.
    """
    path = Path(path)
    if not path.exists():
        raise ModelFileError(f"{path}: no such model file.")
    if path.is_dir():
        raise ModelFileError(f"{path}: is a directory, not a model file.")
    try:
        document = json.loads(path.read_bytes().decode("utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError, RecursionError) as exc:
        reason = " ".join(str(exc).split())[:200] or type(exc).__name__
        raise ModelFileError(
            f"{path}: not a valid JSON model file ({reason})."
        ) from None
    except OSError as exc:
        raise ModelFileError(f"{path}: cannot be read ({exc.strerror}).") from None
    if not isinstance(document, dict) or document.get("format") != MODEL_FORMAT:
        raise ModelFileError(f"{path}: not a faultwatch model file.")
    version = document.get("format_version")
    if version not in _READABLE_MODEL_VERSIONS or isinstance(version, bool):
        raise ModelFileError(
            f"{path}: model format version {version!r}, but this faultwatch reads "
            f"versions {list(_READABLE_MODEL_VERSIONS)}. Re-fit the model with this "
            "version."
        )
    if version >= 2:
        stored = document.get("checksum")
        try:
            expected = model_checksum(document)
        except (TypeError, ValueError) as exc:
            raise ModelFileError(f"{path}: corrupt model file ({exc}).") from None
        if stored != expected:
            raise ModelFileError(
                f"{path}: corrupt model file: its checksum does not match its content "
                "(damaged or edited by hand). Re-fit the model."
            )
    return document


@dataclass(frozen=True)
class SavedModel:
    """A model read back from a file.

    Attributes
    ----------
    monitor : Detector
        The fitted detector (any registered detector).
    denoiser : CausalWaveletDenoiser, WaveletDenoiser or None
        Applied to the data before the detector, when the model was fitted with
        de-noising (the causal one by default; the thesis' offline one, which
        uses later samples, only when asked for).
    time_column : str or None
        Name of the time column of the training data.
    metadata : dict
        Free-form information (training file, row count, dropped columns, ...).
    reading : dict
        How ``fit`` read the training data and what it decided, so that
        ``monitor`` and ``watch`` read new data the same way (format version
        2; empty for version 1 files): ``time_column``, ``time_format``,
        ``timezone``, ``sep``, ``decimal``, ``layout``, ``non_numeric``,
        ``excluded_columns``, ``dropped_constant``, ``units``, ``step``,
        ``train_first_time``, ``train_last_time``, ``train_rows``, and the
        data-quality reference ``quality`` (:mod:`faultwatch.quality`).
    """

    monitor: Any
    denoiser: Any = None
    time_column: str | None = None
    metadata: dict[str, Any] | None = None
    reading: dict[str, Any] = field(default_factory=dict)


def save_model(
    path: str | Path,
    monitor: Any,
    *,
    denoiser: Any = None,
    time_column: str | None = None,
    metadata: dict[str, Any] | None = None,
    reading: dict[str, Any] | None = None,
) -> None:
    """Save a fitted detector (and optional de-noiser) as a JSON model file.

    The file records the detector's ``kind`` (its class name), by which
    :func:`load_model` finds the class in the detector registry, and a
    checksum of its content.

    Parameters
    ----------
    path : str or Path
    monitor : Detector
        A fitted detector.
    denoiser : optional
        A fitted de-noiser applied before the detector.
    time_column : str, optional
        The training data's time column.
    metadata : dict, optional
        Free-form, JSON-able information.
    reading : dict, optional
        How the training data was read (see :class:`SavedModel`).
    """
    payload = {
        "monitor": monitor.to_dict(),
        "denoiser": None if denoiser is None else denoiser.to_dict(),
        "time_column": time_column,
        "metadata": metadata or {},
        "reading": reading or {},
    }
    save_model_file(path, monitor.kind, payload)


def _check_params(path: Path, cls: type, params: object) -> None:
    """The saved constructor parameters have the types of their defaults.

    A number must stay a number, text stays text (or a number where the
    annotation allows one, as ``n_components``), a flag a flag; None only where
    the default is None.
    """
    import inspect

    if params is None:
        return
    if not isinstance(params, dict):
        raise ModelFileError(f"{path}: corrupt model file (params is not a mapping).")
    signature = inspect.signature(cls.__init__).parameters
    for name, value in cls.current_params(params).items():
        if name not in signature:
            raise ModelFileError(
                f"{path}: corrupt model file (unknown parameter {name!r} of "
                f"{cls.__name__})."
            )
        default = signature[name].default
        if default is inspect.Parameter.empty or default is None:
            continue
        if isinstance(default, bool):
            good = isinstance(value, bool)
        elif isinstance(default, int | float):
            good = isinstance(value, int | float) and not isinstance(value, bool)
            good = good and math.isfinite(value)
        elif isinstance(default, str):
            numbers_too = "int" in str(signature[name].annotation)
            good = isinstance(value, str) or (
                numbers_too and isinstance(value, int) and not isinstance(value, bool)
            )
        elif isinstance(default, tuple | list):
            good = isinstance(value, list | tuple)
        else:
            good = True
        if not good:
            raise ModelFileError(
                f"{path}: corrupt model file (parameter {name!r} is {value!r}; "
                f"expected a value like {default!r})."
            )


def load_model(path: str | Path) -> SavedModel:
    """Load a model written by :func:`save_model`.

    Raises
    ------
    ModelFileError
        Missing, corrupt, unknown kind or other format version.
    """
    from .._base import detector_class

    document = load_model_file(path)
    try:
        cls = detector_class(str(document.get("kind")))
    except ModelFileError as exc:
        raise ModelFileError(f"{path}: {exc}") from None
    stored = document.get("monitor")
    if not isinstance(stored, dict):
        raise ModelFileError(f"{path}: corrupt model file (no 'monitor' entry).")
    _check_params(path, cls, stored.get("params"))
    try:
        monitor = cls.from_dict(document["monitor"])
        denoiser = None
        if document.get("denoiser") is not None:
            from ..wavelets import CausalWaveletDenoiser, WaveletDenoiser

            kinds = {
                cls.__name__: cls for cls in (WaveletDenoiser, CausalWaveletDenoiser)
            }
            stored = document["denoiser"]
            kind = stored.get("class", "WaveletDenoiser")
            if kind not in kinds:
                raise ModelFileError(f"{path}: unknown de-noiser {kind!r}.")
            denoiser = kinds[kind].from_dict(stored)
    except ModelFileError:
        raise
    except (KeyError, TypeError, ValueError, AttributeError, IndexError) as exc:
        raise ModelFileError(
            f"{path}: corrupt model file ({type(exc).__name__}: "
            f"{' '.join(str(exc).split())[:200]})."
        ) from None
    reading = document.get("reading") or {}
    metadata = document.get("metadata") or {}
    time_column = document.get("time_column")
    if not isinstance(reading, dict) or not isinstance(metadata, dict):
        raise ModelFileError(f"{path}: corrupt model file (reading/metadata).")
    if time_column is not None and not isinstance(time_column, str):
        raise ModelFileError(f"{path}: corrupt model file (time_column).")
    return SavedModel(
        monitor=monitor,
        denoiser=denoiser,
        time_column=time_column,
        metadata=metadata,
        reading=reading,
    )
