"""Smooth asymmetric actuator saturation, the paper's eq. (4) as corrected.

The paper prints ``tau = tau_M + erf(...)``; the ``+`` is a slip for a product
(see docs/plant.md). The model implemented here is

    tau(phi)   = tau_M(phi) * erf( sqrt(pi) / (2 tau_M(phi)) * phi )
    tau_M(phi) = tau_plus if phi >= 0 else tau_minus,   tau_minus < 0 < tau_plus

Its slope at phi = 0 is 1 from both sides and |tau| < |tau_M| for every real phi.
"""

import math

import numpy as np

_HALF_SQRT_PI = 0.5 * math.sqrt(math.pi)


def _check_bounds(tau_plus, tau_minus):
    if not (math.isfinite(tau_plus) and math.isfinite(tau_minus) and tau_minus < 0.0 < tau_plus):
        raise ValueError(
            f"saturation bounds must be finite with tau_minus < 0 < tau_plus, "
            f"got tau_minus={tau_minus!r}, tau_plus={tau_plus!r}"
        )


def saturate(phi, tau_plus, tau_minus):
    """Applied actuator force/moment for the commanded ``phi`` (eq. 4, corrected).

    ``phi`` is a Python float/int (fast path, ``math.erf``; returns a float) or an
    array-like (``scipy.special.erf`` elementwise; returns an ndarray).

    Raises ValueError unless ``tau_minus < 0 < tau_plus`` (both finite), and for a
    NaN scalar ``phi``: the plant must refuse NaN rather than apply an undefined
    force. Array input propagates NaN elementwise (for analysis and plotting).

    Floating point: mathematically ``tau_minus < tau < tau_plus``; in double
    precision erf rounds to exactly 1 once its argument exceeds about 5.9, so for
    very large ``|phi|`` the result equals the bound. It never lies outside
    ``[tau_minus, tau_plus]``. A subnormal ``phi`` may round to ``tau = 0``.
    """
    _check_bounds(tau_plus, tau_minus)
    if isinstance(phi, (float, int)):
        if phi != phi:
            raise ValueError("saturate: phi is NaN")
        return erf_saturation(phi, tau_plus, tau_minus)
    return saturate_array(np.asarray(phi, dtype=float), tau_plus, tau_minus)


def erf_saturation(phi, tau_plus, tau_minus):
    """eq. (4) of one float, bounds not checked: the form a campaign's batch compiles too."""
    tau_m = tau_plus if phi >= 0.0 else tau_minus
    return tau_m * math.erf(_HALF_SQRT_PI / tau_m * phi)


def saturate_array(phi, tau_plus, tau_minus):
    """eq. (4) elementwise over arrays (``scipy.special.erf``); the bounds may be arrays
    too (one pair per boat, as the campaign engine has them). Bounds are not checked."""
    from scipy.special import erf as _erf_array  # imported here: the plant's hot path needs only math

    tau_m = np.where(phi >= 0.0, tau_plus, tau_minus)
    return tau_m * _erf_array(_HALF_SQRT_PI / tau_m * phi)
