"""Output noise, estimated from the data alone and independently of the model fit.

The signals of a ground test are slow (the Schuler period is 84 min), so a
high-order difference removes them and leaves the noise: for white noise of
standard deviation σ, the third difference Δ³e has variance C(6, 3) σ² = 20 σ².
The scale of Δ³y is taken robustly (median absolute deviation × 1.4826, the
normal-consistent MAD), so a few per cent of bus glitches do not inflate it.

A σ taken from the fit's own residuals could never reveal a misfit; this one can.

Quantised outputs (an ARINC-429 BNR velocity, for example, moves in steps of its
least significant bit) are detected from the lattice the values lie on; the
quantisation error of step q has standard deviation q/√12 (Widrow & Kollár,
*Quantization Noise*, 2008, ch. 4), which floors σ when the white noise is
smaller than one step.
"""

from __future__ import annotations

from dataclasses import dataclass
from math import comb, sqrt

import numpy as np

#: Order of the difference that removes the slow signal [-].
DIFFERENCE_ORDER = 3
#: Normal-consistency factor of the median absolute deviation [-].
MAD_TO_SIGMA = 1.482602218505602


@dataclass(frozen=True)
class NoiseEstimate:
    """Noise of one channel of one run.

    Attributes
    ----------
    sigma : float — the σ used, after floors [SI of the channel]
    sigma_white : float — σ from the differences alone [SI]
    quantum : float or None — detected output step [SI], None when not quantised
    samples : int — samples it was estimated from
    """

    sigma: float
    sigma_white: float
    quantum: float | None
    samples: int


def detect_quantum(values: np.ndarray) -> float | None:
    """The step q of a quantised output, or None.

    The values are quantised when every value lies (to 1 % of q) on the lattice
    ``values[0] + k q`` with q the smallest non-zero step between sorted distinct values.
    """
    return _quanta(np.asarray(values, dtype=float)[None, :])[0]


def _quanta(v: np.ndarray) -> list:
    """:func:`detect_quantum` of every row of v (rows of equal length), vectorised."""
    rows, n = v.shape
    if n < 8:
        return [None] * rows
    srt = np.sort(v, axis=1)
    steps = np.diff(srt, axis=1)
    distinct = 1 + np.count_nonzero(steps > 0, axis=1)
    q = np.where(steps > 0, steps, np.inf).min(axis=1)
    out = []
    for i in range(rows):
        qi = float(q[i])
        if distinct[i] < 2 or not (np.isfinite(qi) and qi > 0):
            out.append(None)
            continue
        k = (v[i] - srt[i, 0]) / qi
        # A genuinely quantised signal reuses its levels: far fewer levels than samples.
        if np.max(np.abs(k - np.round(k))) > 0.01 or distinct[i] > 0.8 * n:
            out.append(None)
        else:
            out.append(qi)
    return out


def estimate_noise(values: np.ndarray, floor: float = 0.0) -> NoiseEstimate:
    """Robust noise σ of one channel of one run.

    Parameters
    ----------
    values : ndarray — the channel's samples, in time order [SI]
    floor : float — smallest σ to return [SI] (a profile's noise floor)
    """
    return estimate_noise_rows(np.asarray(values, dtype=float)[None, :], [floor])[0]


def estimate_noise_rows(values: np.ndarray, floors) -> list[NoiseEstimate]:
    """:func:`estimate_noise` of every row of ``values`` (channels of equal length, one per
    row, each in time order [SI]) with its floor, in one vectorised pass."""
    v = np.asarray(values, dtype=float)
    rows, n = v.shape
    quanta = _quanta(v)
    if n <= DIFFERENCE_ORDER + 2:
        white = np.zeros(rows)
    else:
        d = np.diff(v, n=DIFFERENCE_ORDER, axis=1)
        mad = np.median(np.abs(d - np.median(d, axis=1, keepdims=True)), axis=1)
        white = MAD_TO_SIGMA * mad / sqrt(comb(2 * DIFFERENCE_ORDER, DIFFERENCE_ORDER))
    out = []
    for i in range(rows):
        sigma = float(white[i])
        q = quanta[i]
        if q is not None:
            sigma = max(sigma, q / sqrt(12.0))
        sigma = max(sigma, float(floors[i]))
        out.append(NoiseEstimate(sigma=float(sigma), sigma_white=float(white[i]), quantum=q, samples=int(n)))
    return out
