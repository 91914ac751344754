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


# Gain that each law's disturbance rejection rests on (scaled by ``compare``): the STA's
# k2, the BSMC's switching gain eta, the PID's integral gain.
REJECTION_GAIN = {"bstc": "k2", "bsmc": "eta", "pid": "ki"}


def compare(
    case: str = "case2_gust",
    controllers: tuple[str, ...] = ("bstc", "bsmc", "pid"),
    scales: tuple[float, ...] = (1.0, 0.5, 0.25),
    overlays: tuple[str, ...] = (),
    window: tuple[float, float] = (5.0, 20.0),
    profile: str = "paper",
) -> list[dict]:
    """Max |error| per channel over ``window`` (s) on ``case`` in plant ``profile``, for each
    controller with its rejection gain (:data:`REJECTION_GAIN`, every channel) scaled,
    without and with the ``dob`` overlay."""
    import dataclasses

    from quad_control.core.metrics import compute_metrics
    from quad_control.core.runner import run_closed_loop
    from quad_control.core.scenario import load_run

    rows = []
    for ctrl in controllers:
        for scale in scales:
            for dob in (False, True):
                setup = load_run(
                    case, ctrl, overlays=(*overlays, *(("dob",) if dob else ())), profile=profile
                )
                params = setup.controller.params
                gain = REJECTION_GAIN[ctrl]
                changes = {
                    f"{ch}_{gain}": scale * getattr(params, f"{ch}_{gain}")
                    for ch in ("z", "phi", "theta", "psi")
                }
                setup.controller.set_gains(dataclasses.replace(params, **changes))
                res = run_closed_loop(setup)
                m = compute_metrics(res.t, res.x, res.ref, res.u, window=window)
                rows.append(
                    {
                        "controller": ctrl,
                        "gain": gain,
                        "scale": scale,
                        "dob": dob,
                        "profile": profile,
                        **{
                            f"{ch}_max": m[f"{ch}_max_abs_error"]
                            for ch in ("z", "phi", "theta", "psi")
                        },
                    }
                )
    return rows


def main(argv: list[str] | None = None) -> int:
    """``compare [--profile paper|physical] [--overlay NAME]``: the docs/observer.md table
    (max |error| over 5-20 s of case 2 with the rejection gain scaled, without and with the
    DOB), after a header line naming case, profile and overlays. Exit 2 with one line for an
    unknown profile, overlay or case."""
    import argparse
    import sys

    from quad_common.schema import ConfigError
    from quad_control.core.scenario import DEFAULT_PROFILE, profile_file

    ap = argparse.ArgumentParser(
        prog="python -m quad_control.core.observer", description=main.__doc__
    )
    ap.add_argument("command", choices=("compare",))
    ap.add_argument("--case", default="case2_gust")
    ap.add_argument(
        "--profile",
        default=DEFAULT_PROFILE,
        help="plant profile config/profiles/<NAME>.yaml (paper|physical; default paper)",
    )
    ap.add_argument("--overlay", action="append", default=[])
    args = ap.parse_args(argv)
    try:
        profile_file(args.profile)
        rows = compare(args.case, overlays=tuple(args.overlay), profile=args.profile)
    except ConfigError as exc:
        print(f"observer: {exc}", file=sys.stderr)
        return 2
    print(
        f"{args.case}, profile {args.profile}, overlays "
        f"{'+'.join(args.overlay) or 'none'} (+ dob where DOB on), max abs error over "
        f"5-20 s"
    )
    print(
        "| controller | gain x scale | DOB | max abs e_z (m) | e_phi (rad) | e_theta (rad) | "
        "e_psi (rad) |"
    )
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['controller']} | {r['gain']} x {r['scale']:g} | "
            f"{'on' if r['dob'] else 'off'} | {r['z_max']:.3e} | {r['phi_max']:.3e} | "
            f"{r['theta_max']:.3e} | {r['psi_max']:.3e} |"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
