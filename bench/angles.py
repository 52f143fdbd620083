"""The bench's two angle conventions: every angle the bench wraps is wrapped here.

- A heading (an azimuth of the table, the unit or a plan) is in [0, 360).
- A difference of two angles (an error, a move, a gap) is the signed difference in
  (-180, 180]: exactly half a turn is +180. The report defines its azimuth errors so (its
  schema: exclusiveMinimum -180, maximum 180), and with the same convention for a move the
  table goes half a turn the positive way (ICD part B leaves that choice open).

Each takes a float or an array and gives the same back; a float32 array stays float32 (the
unit's DSP arithmetic). Rounding never takes a result out of its interval: a heading's mod
that rounds to 360 itself (-1e-17 mod 360 is 360.0) is folded back to 0, and a difference
is made of exact fmods (see `difference_deg`). Both work at the size of a turn, so a small
difference comes back to within about 1e-13 degree.
"""

from __future__ import annotations

from typing import Any, overload

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.floating[Any]]


def _floats(angle_deg: npt.ArrayLike) -> FloatArray:
    """As a floating array, of the input's own precision if it has one."""
    angles = np.asarray(angle_deg)
    return angles if np.issubdtype(angles.dtype, np.floating) else angles.astype(np.float64)


def _like(angle_deg: npt.ArrayLike, wrapped: FloatArray) -> Any:
    """A Python number gives a float back; numpy input what a ufunc would give (a scalar of
    its dtype for a scalar, an array otherwise)."""
    if isinstance(angle_deg, int | float) and not isinstance(angle_deg, np.generic):
        return float(wrapped)
    return wrapped[()]


def _mod_360(angles: FloatArray) -> FloatArray:
    """angles mod 360 in [0, 360), in the angles' precision."""
    turn = angles.dtype.type(360)
    wrapped = np.mod(angles, turn)
    return np.where(wrapped >= turn, angles.dtype.type(0), wrapped)


@overload
def heading_deg(angle_deg: float) -> float: ...
@overload
def heading_deg(angle_deg: npt.ArrayLike) -> Any: ...
def heading_deg(angle_deg: npt.ArrayLike) -> Any:
    """A heading in [0, 360)."""
    return _like(angle_deg, _mod_360(_floats(angle_deg)))


@overload
def difference_deg(angle_deg: float) -> float: ...
@overload
def difference_deg(angle_deg: npt.ArrayLike) -> Any: ...
def difference_deg(angle_deg: npt.ArrayLike) -> Any:
    """An angle difference in (-180, 180].

    180 - fmod(fmod(180 - a, 360) + 360, 360): fmod is exact, the inner one lies in
    (-360, 360), the outer one in [0, 360) even where the sum rounds up to 720, so the result
    needs no folding back. (The report's azimuth errors have always been made so: the same
    arithmetic keeps them to the bit.)
    """
    angles = _floats(angle_deg)
    half, turn = angles.dtype.type(180), angles.dtype.type(360)
    return _like(angle_deg, half - np.fmod(np.fmod(half - angles, turn) + turn, turn))


def short_way(from_deg: float, to_deg: float) -> float:
    """The azimuth change in (-180, 180] that takes `from_deg` to `to_deg`."""
    return difference_deg(to_deg - from_deg)
