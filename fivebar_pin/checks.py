"""Checks of user input for the library's public functions: a bad value is a
:class:`~fivebar_pin.errors.ProblemError` naming the argument and the value, never a TypeError
from deep inside numpy, CasADi or Pinocchio."""

from __future__ import annotations

from .errors import ProblemError

_CONDITIONS = {"positive": ("a positive number", lambda v: v > 0),
               "nonnegative": ("a number >= 0", lambda v: v >= 0),
               "finite": ("a finite number", lambda v: True)}


def is_real_number(value) -> bool:
    """An int, a float or a numpy real scalar (np.float32, np.int64, ...); not a bool, a
    complex number, a string, an array or None."""
    import numbers

    import numpy as np

    return (isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))
            and not isinstance(value, np.ndarray))


def check_number(name: str, value, condition: str = "positive", *, optional: bool = False,
                 what: str | None = None) -> float | None:
    """``value`` as a float: a finite real number (:func:`is_real_number`) that is
    ``condition`` ("positive", "nonnegative" or "finite"); None passes if ``optional``.
    ProblemError otherwise, naming ``name`` and the value. ``what`` replaces the default
    description ("a positive number", ...) in the message."""
    import math

    if optional and value is None:
        return None
    text, holds = _CONDITIONS[condition]
    if is_real_number(value):
        try:
            number = float(value)
        except (OverflowError, ValueError):  # a Fraction or int too large for a float
            number = math.nan
        if math.isfinite(number) and holds(number):
            return number
    raise ProblemError(f"{name} must be {what or text}{' or None' if optional else ''}, got "
                       f"{describe_value(value)}")


def check_integer(name: str, value, minimum: int | None = None, maximum: int | None = None,
                  *, what: str | None = None) -> int:
    """``value`` as an int: a Python or numpy integer (not a bool, not a float such as 2.0)
    within [minimum, maximum]; ProblemError otherwise, naming ``name`` and the value."""
    import numpy as np

    if isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_)):
        number = int(value)
        if (minimum is None or number >= minimum) and (maximum is None or number <= maximum):
            return number
    if what is None:
        what = "an integer"
        if minimum is not None and maximum is not None:
            what += f" within {minimum}..{maximum}"
        elif minimum is not None:
            what += f" >= {minimum}"
        elif maximum is not None:
            what += f" <= {maximum}"
    raise ProblemError(f"{name} must be {what}, got {describe_value(value)}")


def check_flag(name: str, value) -> bool:
    """``value`` as a bool: True or False (or a numpy bool); ProblemError for anything else
    (a string "no", 0, 1, None), naming ``name`` and the value."""
    import numpy as np

    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    raise ProblemError(f"{name} must be True or False, got {describe_value(value)}")


def describe_value(value, limit: int = 80) -> str:
    """A short, one-line description of a value for an error message: its repr (cut at
    ``limit`` characters), with the type where the repr does not show it."""
    import numpy as np

    if isinstance(value, np.ndarray):
        shape = f"an array of shape {value.shape} and dtype {value.dtype}"
        if 0 < value.size <= 8:
            text = " ".join(np.array2string(value, separator=", ").split())
            if len(text) <= limit:
                return f"{text} ({shape})"
        return shape
    text = " ".join(repr(value).split())
    if len(text) > limit:
        text = text[: limit - 3] + "..."
    if type(value) in (str, int, float, bool, type(None)):
        return text
    return f"{text} ({type(value).__name__})"


def check_instance(name: str, value, cls, *, optional: bool = False,
                   what: str | None = None):
    """``value`` unchanged if it is a ``cls`` (or None with ``optional``); ProblemError
    otherwise, ``{name} must be {what}, got {describe_value(value)}``, ``what`` by default
    "a CLS" (plus " (or None for the default)" when ``optional``)."""
    if isinstance(value, cls) or (optional and value is None):
        return value
    if what is None:
        what = f"a {cls.__name__}" + (" (or None for the default)" if optional else "")
    raise ProblemError(f"{name} must be {what}, got {describe_value(value)}")


def check_pair(name: str, value, what: str) -> tuple[float, float]:
    """``value`` as two floats: a sequence of exactly two real numbers
    (:func:`is_real_number`); ProblemError ``{name} must be {what}, got ...`` otherwise.
    Ranges and orders are the caller's to check."""
    if (isinstance(value, (str, bytes, dict)) or not hasattr(value, "__len__")
            or len(value) != 2 or not all(map(is_real_number, value))):
        raise ProblemError(f"{name} must be {what}, got {describe_value(value)}")
    return float(value[0]), float(value[1])


_KINDS = {"b": "booleans", "c": "complex numbers", "U": "strings", "S": "strings"}


def real_vector(value, size: int, expected: str, wrong_size=None):
    """``value`` as a new (size,) float array: a 1-D sequence of ``size`` real numbers (a
    list, a tuple, an integer or float array). ProblemError otherwise, each message
    ``{expected}, got ...``: None, a string or a dict, a scalar, an array of another
    shape, booleans, complex numbers or strings, another length (``wrong_size(n)`` gives
    that message instead when given). Finiteness is the caller's to check."""
    import numpy as np

    if value is None or isinstance(value, (str, bytes, dict)):
        raise ProblemError(f"{expected}, got {describe_value(value)}")
    try:
        array = np.asarray(value)
    except (ValueError, TypeError) as exc:  # ragged nesting
        raise ProblemError(f"{expected}, got {describe_value(value)} ({exc})") from None
    if array.dtype == object and array.ndim == 1 and all(map(is_real_number, array)):
        array = array.astype(float)
    if array.ndim != 1:
        got = (f"the scalar {describe_value(value)}" if array.ndim == 0
               else f"an array of shape {array.shape}")
        raise ProblemError(f"{expected}, got {got}"
                           + (" (give it flat, not as rows)" if array.size == size else ""))
    if array.dtype.kind not in "iuf":
        what = _KINDS.get(array.dtype.kind, f"values of dtype {array.dtype}")
        raise ProblemError(f"{expected}, got {what}: {describe_value(value)}")
    if array.size != size:
        raise ProblemError(wrong_size(array.size) if wrong_size is not None
                           else f"{expected}, got {describe_value(value)}")
    return np.array(array, dtype=float)
