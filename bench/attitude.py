"""Direction cosine matrices and 3-2-1 Euler angles in NED, and the attitude of a unit's case.

Convention: `dcm_from_euler` returns C_n^b, the matrix that takes NED coordinates into body
coordinates, C_n^b = R1(roll) R2(pitch) R3(azimuth) with R_k the frame rotation about axis k.
A body frame turned by an angle about its own z axis is then R3(angle) C_n^b, which is how a
unit on a table slot and the table's surveyed zero combine (`case_attitude`). Every function
broadcasts over numpy arrays, so the emulator can turn a whole sampling window in one call.

A rate table is a chain of gimbals: the outer axis turns on the base, the middle axis rides
on the outer one and the inner axis on the middle one, carrying the platform. At the table's
zero every gimbal frame is the base frame, and each axis turns about its own frame axis:
azimuth about z (down), pitch about y, roll about x. The platform is then
C = R_inner R_middle R_outer C_base, so the table's angles are the platform's 3-2-1 Euler
angles only for ICD part B's order (outer azimuth, middle pitch, inner roll).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bench.model import azimuth_from_rad

FloatArray = NDArray[np.float64]

# A table's axes from the outer gimbal to the inner one, each with its sense: +1 when a
# positive angle turns the platform right-handed about the axis's frame axis, -1 otherwise.
GimbalChain = tuple[tuple[str, int], ...]
ICD_GIMBAL_CHAIN: GimbalChain = (("azimuth", 1), ("pitch", 1), ("roll", 1))  # ICD part B
# The frame axis each table axis turns about: x = 0, y = 1, z = 2 (NED at the table's zero).
FRAME_AXIS = {"azimuth": 2, "pitch": 1, "roll": 0}


def frame_rotation(axis: int, angle_deg: ArrayLike) -> FloatArray:
    """R_k(angle), k = `axis` (0 x, 1 y, 2 z): coordinates of a vector in a frame turned by
    `angle` about that axis (right-handed); shape (..., 3, 3)."""
    a = np.radians(np.asarray(angle_deg, dtype=np.float64))
    c, s = np.cos(a), np.sin(a)
    matrix = np.zeros((*a.shape, 3, 3))
    matrix[..., axis, axis] = 1.0
    i, j = (axis + 1) % 3, (axis + 2) % 3
    matrix[..., i, i] = matrix[..., j, j] = c
    matrix[..., i, j], matrix[..., j, i] = s, -s
    return matrix


def frame_rotation_z(angle_deg: ArrayLike) -> FloatArray:
    """R3(angle): coordinates of a vector in a frame turned by `angle` about z (right-handed)."""
    return frame_rotation(2, angle_deg)


def dcm_from_euler(azimuth_deg: ArrayLike, pitch_deg: ArrayLike, roll_deg: ArrayLike) -> FloatArray:
    """C_n^b for the 3-2-1 sequence azimuth (yaw), pitch, roll; shape (..., 3, 3)."""
    psi, theta, gamma = (
        np.radians(np.asarray(v, dtype=np.float64)) for v in (azimuth_deg, pitch_deg, roll_deg)
    )
    psi, theta, gamma = np.broadcast_arrays(psi, theta, gamma)
    cp, sp = np.cos(psi), np.sin(psi)
    ct, st = np.cos(theta), np.sin(theta)
    cg, sg = np.cos(gamma), np.sin(gamma)
    rows = [
        [ct * cp, ct * sp, -st],
        [sg * st * cp - cg * sp, sg * st * sp + cg * cp, sg * ct],
        [cg * st * cp + sg * sp, cg * st * sp - sg * cp, cg * ct],
    ]
    return np.stack([np.stack(row, -1) for row in rows], -2)


def euler_from_dcm(dcm: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(azimuth in [0, 360), pitch, roll) in degrees from C_n^b; inverse of `dcm_from_euler`.

    Pitch is limited to [-90, 90]; at exactly +-90 azimuth and roll are not separable and the
    split returned is arbitrary (the table's pitch travel is far from it).
    """
    c = np.asarray(dcm, dtype=np.float64)
    pitch = np.degrees(np.arcsin(np.clip(-c[..., 0, 2], -1.0, 1.0)))
    azimuth = azimuth_from_rad(np.arctan2(c[..., 0, 1], c[..., 0, 0]))
    roll = np.degrees(np.arctan2(c[..., 1, 2], c[..., 2, 2]))
    return azimuth, pitch, roll


def case_attitude(
    table_az: ArrayLike,
    table_pitch: ArrayLike,
    table_roll: ArrayLike,
    north_offset_deg: ArrayLike,
    slot_offset_deg: ArrayLike,
    gimbal: GimbalChain = ICD_GIMBAL_CHAIN,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """True attitude (azimuth, pitch, roll) of a unit's case from the table's read-back angles.

    The table's zero points at true azimuth `north_offset_deg`: the base is NED turned by it
    about down. `gimbal` lists the axes outer to inner with their senses (the table map's);
    each turns the platform within the frame of the gimbal outside it, so
    C_platform = R_inner R_middle R_outer R3(north_offset). With ICD part B's order (the
    default) that is the 3-2-1 sequence of (azimuth + north_offset, pitch, roll). A unit on a
    slot is turned by `slot_offset_deg` about the platform's own z axis:
    C_case = R3(slot) C_platform. At level this reduces to a plain sum of the three azimuths;
    tilted, the slot turn redistributes the tilt between pitch and roll.
    """
    angles = {"azimuth": table_az, "pitch": table_pitch, "roll": table_roll}
    platform = frame_rotation_z(north_offset_deg)
    for axis, sense in gimbal:
        platform = frame_rotation(FRAME_AXIS[axis], np.multiply(sense, angles[axis])) @ platform
    return euler_from_dcm(frame_rotation_z(slot_offset_deg) @ platform)
