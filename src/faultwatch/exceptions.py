"""Exceptions and warnings raised by faultwatch.

The hierarchy::

    FaultwatchError
    ├── DataError            (also ValueError)  bad input data: NaN, missing column, ...
    ├── NotFittedError       (also ValueError, AttributeError)
    └── ModelFileError       (also ValueError)  corrupt or wrong-version model file
    FaultwatchWarning        (UserWarning)

Every message states what is wrong, what was expected, and how to fix it.

May import: the standard library only (the bottom of the package: every other module
may import this one).
"""

from __future__ import annotations

__all__ = [
    "DataError",
    "FaultwatchError",
    "FaultwatchWarning",
    "ModelFileError",
    "NotFittedError",
]


class FaultwatchError(Exception):
    """Base class of every error faultwatch raises on purpose."""


class DataError(FaultwatchError, ValueError):
    """Input data that cannot be used as given (NaN, missing column, ...)."""


class NotFittedError(FaultwatchError, ValueError, AttributeError):
    """A model was used before ``fit``."""


class ModelFileError(FaultwatchError, ValueError):
    """A saved model that is corrupt, of another kind, or of another format version."""


class FaultwatchWarning(UserWarning):
    """Base class of faultwatch's warnings."""
