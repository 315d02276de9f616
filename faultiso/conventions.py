"""Frames, angles, signs and parameter names, written once for all of faultiso.

Frames
------
n : navigation frame, local-level NED (north, east, down) at the unit.
b : body frame of a strapdown unit, FRD (forward, right, down).
p : platform frame of a gimballed unit: level, its x axis at the platform
    azimuth (clockwise from north), z down.  A north-slaved platform has
    azimuth 0 whatever the table heading.

Angles
------
Euler sequence heading-pitch-roll (z-y-x), as in pyins:
``dcm_nb = Rz(heading) @ Ry(pitch) @ Rx(roll)``, so ``v_n = dcm_nb @ v_b``.
Heading is clockwise from true north, pitch is nose-up positive, roll is
right-wing-down positive.

Sign of an error
----------------
An error is **indicated minus true**.  An accelerometer bias of +100 µg means
the accelerometer reads 100 µg more than the true specific force; an
alignment error of +0.1 mrad in pitch means the unit believes it is pitched
0.1 mrad more nose-up than it is.

Alignment errors are errors of the initial Euler angles at navigation start
(as ``pyins.sim.perturb_pva`` applies them).  They are initial conditions of the
attitude error; when the table moves later they do not rotate with it.

Everything inside the code is SI; reporting units are converted in
:mod:`faultiso.units`.
"""

from __future__ import annotations

import numpy as np

from faultiso.model.parameters import ALL_NAMES, CORE_FAMILIES, SPECS, ParameterSpec

#: Frame letters used in names such as ``vel_n_mps`` and ``dcm_nb``.
FRAMES = {
    "n": "navigation frame, local-level NED (north, east, down)",
    "b": "body frame, FRD (forward, right, down)",
    "p": "platform frame of a gimballed unit: level, x at the platform azimuth, z down",
}

#: The error sign convention, quoted in reports.
SIGN_CONVENTION = "indicated minus true"

MECHANIZATIONS = ("strapdown", "platform")


# The parameter families (faultiso.model.parameters) are the one definition of every
# parameter: its name, kind, axis, reporting unit, frame, paper symbol, label and default
# tolerance.  The names below are derived from them and kept for the code that imports
# them from here.

#: The seed paper's nine parameters (the core families), in canonical order.  The default
#: tolerances are the foundation issue's table; they are illustrative, not a maintenance
#: manual's limits.
PARAMETER_SPECS: tuple[ParameterSpec, ...] = tuple(s for f in CORE_FAMILIES for s in f.specs())

#: The nine core parameters' specs, by canonical name.
PARAMETERS: dict[str, ParameterSpec] = {p.name: p for p in PARAMETER_SPECS}
#: The nine core names, in canonical order.
PARAMETER_NAMES: tuple[str, ...] = tuple(p.name for p in PARAMETER_SPECS)
#: Every canonical name of every family, in canonical order.
ALL_PARAMETER_NAMES: tuple[str, ...] = ALL_NAMES
#: Every family's spec, by canonical name.
ALL_PARAMETERS: dict[str, ParameterSpec] = dict(SPECS)

#: The seed paper's Table 3 symbols mapped to canonical names.
PAPER_SYMBOLS: dict[str, str] = {p.paper_symbol: p.name for p in PARAMETER_SPECS if p.paper_symbol}

#: Default tolerance table [reporting unit]: 100 µg, 0.01 deg/h, 0.1 mrad level, 1 mrad heading.
DEFAULT_TOLERANCES: dict[str, float] = {p.name: p.default_tolerance for p in PARAMETER_SPECS}

#: Separator between a parameter name and a run id in a run-level copy.
RUN_SEPARATOR = "@"


def run_level_name(name: str, run_id: str) -> str:
    """Name of the run-level copy of ``name`` for run ``run_id``: ``<name>@<run_id>``."""
    return f"{name}{RUN_SEPARATOR}{run_id}"


def split_name(full_name: str) -> tuple[str, str | None]:
    """Split ``"pitch_alignment@r2"`` into ``("pitch_alignment", "r2")``; unit-level gives ``None``."""
    base, sep, run_id = full_name.partition(RUN_SEPARATOR)
    return base, (run_id if sep else None)


def spec_of(full_name: str) -> ParameterSpec:
    """The :class:`ParameterSpec` of a canonical or run-level name.

    Raises
    ------
    KeyError
        When the base name is not canonical; the message lists the valid names.
    """
    base, _ = split_name(full_name)
    try:
        return ALL_PARAMETERS[base]
    except KeyError:
        raise KeyError(
            f"unknown parameter {full_name!r}; expected one of {', '.join(ALL_PARAMETER_NAMES)}"
            " (optionally followed by @<run_id>)"
        ) from None


# ----------------------------------------------------------------------------------------
# Attitude
# ----------------------------------------------------------------------------------------

def rot_x(angle_rad: float) -> np.ndarray:
    """Right-handed rotation about x: maps a vector in the rotated frame into the base frame."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(angle_rad: float) -> np.ndarray:
    """Right-handed rotation about y."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(angle_rad: float) -> np.ndarray:
    """Right-handed rotation about z."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def dcm_nb_from_euler(heading_rad: float, pitch_rad: float, roll_rad: float) -> np.ndarray:
    """Body-to-NED direction-cosine matrix, z-y-x sequence: ``Rz(ψ) Ry(θ) Rx(φ)``.

    This is the seed paper's matrix [M] of eq. (10) with its third row read as
    "down" (the paper prints NEV).  ``v_n = dcm_nb @ v_b``.
    """
    return rot_z(heading_rad) @ rot_y(pitch_rad) @ rot_x(roll_rad)


def euler_from_dcm_nb(dcm_nb: np.ndarray) -> tuple[float, float, float]:
    """Inverse of :func:`dcm_nb_from_euler`: (heading, pitch, roll) [rad], heading in [0, 2π)."""
    pitch = -np.arcsin(np.clip(dcm_nb[2, 0], -1.0, 1.0))
    roll = np.arctan2(dcm_nb[2, 1], dcm_nb[2, 2])
    heading = np.arctan2(dcm_nb[1, 0], dcm_nb[0, 0]) % (2 * np.pi)
    return float(heading), float(pitch), float(roll)


def euler_error_to_tilt_n(heading_rad, pitch_rad) -> np.ndarray:
    """Matrix E mapping Euler-angle errors (roll, pitch, heading) [rad] to the
    small attitude-error vector ψ_n [rad] in NED.

    With the indicated attitude ``dcm_nb_ind = (I + [ψ_n×]) dcm_nb`` and
    ``dcm_nb = Rz(ψ) Ry(θ) Rx(φ)``, differentiating gives
    ψ_n = ẑ δψ + Rz(ψ) ŷ δθ + Rz(ψ) Ry(θ) x̂ δφ to first order (the product
    rule applied to the three elementary rotations; see docs/theory.md).  The columns of E are those three axes,
    in the order (roll, pitch, heading).  Roll and pitch are independent of the
    roll angle itself.

    Written out (the products of :func:`rot_z` and :func:`rot_y` with the unit axes):
    Rz(ψ) Ry(θ) x̂ = (cos ψ cos θ, sin ψ cos θ, −sin θ) and Rz(ψ) ŷ = (−sin ψ, cos ψ, 0).
    ``heading_rad`` and ``pitch_rad`` may be arrays of one shape S: the result then has
    shape S + (3, 3), one E per element (a moving table's sub-steps build thousands).
    """
    psi, theta = np.broadcast_arrays(np.asarray(heading_rad, dtype=float), np.asarray(pitch_rad, dtype=float))
    cp, sp, ct, st = np.cos(psi), np.sin(psi), np.cos(theta), np.sin(theta)
    e = np.zeros(psi.shape + (3, 3))
    e[..., 0, 0], e[..., 1, 0], e[..., 2, 0] = cp * ct, sp * ct, -st
    e[..., 0, 1], e[..., 1, 1] = -sp, cp
    e[..., 2, 2] = 1.0
    return e
