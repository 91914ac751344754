"""The disturbance-observer table of docs/observer.md: each law with its rejection gain scaled,
without and with the ``dob`` overlay.

``python -m quad_control.experiments.observer_compare compare [--profile paper|physical]
[--overlay NAME]``
"""

from __future__ import annotations

import argparse
import dataclasses
import sys

from quad_common.schema import ConfigError
from quad_control.core.controllers import law_names, law_spec
from quad_control.core.metrics import compute_metrics
from quad_control.core.runner import run_closed_loop
from quad_control.core.scenario import DEFAULT_PROFILE, load_run, profile_file


def compare(
    case: str = "case2_gust",
    controllers: tuple[str, ...] = law_names(paper=True),
    scales: tuple[float, ...] = (1.0, 0.5, 0.25),
    overlays: tuple[str, ...] = (),
    window: tuple[float, float] = (5.0, 20.0),
    profile: str = "paper",
) -> list[dict]:
    """Max |error| per channel over ``window`` (s) on ``case`` in plant ``profile``, for each
    controller with its rejection gain (``Law.rejection_gain``, every channel) scaled,
    without and with the ``dob`` overlay."""
    rows = []
    for ctrl in controllers:
        for scale in scales:
            for dob in (False, True):
                setup = load_run(
                    case, ctrl, overlays=(*overlays, *(("dob",) if dob else ())), profile=profile
                )
                params = setup.controller.params
                gain = law_spec(ctrl).rejection_gain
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
    ap = argparse.ArgumentParser(
        prog="python -m quad_control.experiments.observer_compare", description=main.__doc__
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
