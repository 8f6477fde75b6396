"""Length units as capture files name them."""

from __future__ import annotations

from mocapkit.errors import MocapkitError

MM_PER_UNIT = {
    "mm": 1.0,
    "millimeter": 1.0,
    "millimeters": 1.0,
    "millimetre": 1.0,
    "cm": 10.0,
    "dm": 100.0,
    "m": 1000.0,
    "meter": 1000.0,
    "meters": 1000.0,
    "metre": 1000.0,
    "in": 25.4,
    "inch": 25.4,
    "ft": 304.8,
}


def mm_per_unit(units: str) -> float:
    """Millimetres in one ``units`` (``"m"`` -> 1000).

    Raises
    ------
    MocapkitError
        For a unit mocapkit does not know; lengths are never guessed.
    """
    try:
        return MM_PER_UNIT[str(units).strip().lower()]
    except KeyError:
        raise MocapkitError(f"unknown length unit {units!r} (use mm, cm, m or in)") from None
