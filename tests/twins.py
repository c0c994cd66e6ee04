"""The FMI 3.0 twins by modelIdentifier, and test parameters over them.

A test of a native FMU is slow (its FMUs are compiled, and the quick suite keeps one closed
loop of each flavour), so a parameter naming one carries the slow mark.
"""

from __future__ import annotations

import numpy as np
import pytest

PYTHON3 = ["FingerPlant3", "BacksteppingController3"]
NATIVE3 = ["FingerPlantNative3", "BacksteppingControllerNative3"]
ALL3 = PYTHON3 + NATIVE3


def is_native(name: str) -> bool:
    return "Native" in name


def by_name(names: list[str]) -> list[object]:
    """pytest parameters of FMU names, the native ones marked slow."""
    return [pytest.param(n, id=n, marks=[pytest.mark.slow] if is_native(n) else []) for n in names]


def same_rows(a, b) -> bool:
    """The same recorded rows, bit for bit."""
    a, b = np.asarray(a), np.asarray(b)
    return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()
