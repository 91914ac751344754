"""Nonlinear disturbance observer (DOB) per channel, an option of every controller.

For each channel ``x`` in (z, phi, theta, psi) the controllers' model is
``x_ddot = f_x + b_x U_x + Delta_x`` (controllers/base.py). The observer (Chen's nonlinear
DOB, first order) estimates the lumped ``Delta_x`` from the measured rate ``x_dot`` and the
applied input, without differentiating the measurement::

    d_hat = p + L x_dot
    p_dot = -L p - L (L x_dot + f_x + b_x U_x)      =>   d_hat_dot = L (Delta_x - d_hat)

``L`` (1/s) is the observer bandwidth of the channel; its estimate follows the true
disturbance through a first-order lag of time constant 1/L. Discretised with the control
period T (forward Euler, U = the applied input held over the period) the estimate obeys
``d_hat[k+1] = d_hat[k] + L T (Delta_avg - d_hat[k])`` when the model is exact: stable for
``0 < L T < 2``, converging without ringing for ``L T <= 1`` (parameter range).

The law then uses ``acc - d_hat`` instead of ``acc`` (feed-forward compensation), so the
sliding surface only sees ``Delta - d_hat``. Parameters ``observer.enabled`` (default false:
the paper's laws unchanged) and ``observer.bandwidth`` [4]; missing ``observer.*`` keys take
these defaults, like the sensor noise group. docs/observer.md has the measurements.
"""

from __future__ import annotations

from numba import njit

from quad_common.schema import Field

OBSERVER_SCHEMA: tuple[Field, ...] = (
    Field(
        "observer.enabled",
        bool,
        False,
        "add the disturbance observer's estimate as feed-forward (false: the paper's laws)",
    ),
    Field(
        "observer.bandwidth",
        list,
        [20.0, 20.0, 20.0, 20.0],
        "observer bandwidth L per channel z, phi, theta, psi, 1/s (L * control_period <= 1)",
        low=0.0,
        low_open=True,
        high=1.0e4,
        length=4,
    ),
)


@njit(cache=True)
def dob_estimate(p: float, gain: float, rate: float) -> float:
    """d_hat = p + L x_dot (units of the channel's acceleration)."""
    return p + gain * rate


@njit(cache=True)
def dob_advance(p: float, gain: float, rate: float, f: float, bu: float, dt: float) -> float:
    """Observer state after one period dt: p + dt (-L p - L (L x_dot + f + b U))."""
    return p + dt * (-gain * p - gain * (gain * rate + f + bu))
