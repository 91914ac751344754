"""Reproduction audit of what the paper leaves open (issue 11, item 4).

    python -m quad_control.reproduce [--out DIR] [--readings A,B,...] [--duration S]
                                     [--workers N] [--list]

For every open detail (attitude references, BSMC/PID gains, solver and control rate, how Delta
and the gust enter, sat vs sign, and the tables' measures) the named readings of
:mod:`quad_control.reproduce_readings` are run, each as one change from the baseline (the
paper profile as configured), plus a few named combinations, on the batch simulator
(:mod:`quad_control.reproduce_sim`: vehicles sharing a plant and controller configuration
are stepped together; groups run on ``--workers`` processes). For each reading: Table 3
(case 1, band entry per law) and Table 4 (case 2, max |attitude error| per law and channel)
against the paper with relative errors, whether all are within 10 % and whether the paper's
ranking (BSTC < BSMC < PID) holds. Writes DIR/reproduce.md, DIR/reproduce.json and
DIR/reproduce.png (default DIR: runs/reproduce_<YYYYmmdd-HHMMSS> under the current folder).
``--backend dask [--scheduler tcp://HOST:PORT]``: the groups run on a dask cluster
(quad_control.parallel; each group's generated overlay file travels with it).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import sys
import tempfile
import time
from collections.abc import Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any, NoReturn

from quad_common.schema import ConfigError
from quad_control.core.controllers import controller_class
from quad_control.core.controllers.base import load_params
from quad_control.core.reference import load_reference_params
from quad_control.core.scenario import config_dir, node_param_files
from quad_control.paper_tables import PAPER_MAX_ERROR_RAD, PAPER_RISE_TIME_S
from quad_control.parallel import JobError, add_backend_arguments, as_backend, make_backend
from quad_control.reproduce_readings import (
    LAWS,
    READINGS,
    Variant,
    factorial_variants,
    params_yaml_text,
    variants,
)
from quad_control.reproduce_report import (  # noqa: F401 (render_factorial: re-exported)
    ANGLES,
    TOLERANCE,
    name_list,
    plot,
    render,
    render_factorial,
)
from quad_control.reproduce_sim import GroupJob, VehicleJob, simulate_group
from quad_sim.core.disturbance import DisturbanceParams, load_disturbance_params
from quad_sim.core.plant import load_plant

CASES = ("case1_climb", "case2_gust")
_PER_VEHICLE_NODES = ("reference_node", "disturbance_node")


# -- planning: variants -> groups of vehicles -------------------------------------------------


_WRITTEN: dict[tuple[str, str, str], str] = {}


def _write(tmp: Path, params: Mapping[str, Any], header: str) -> str:
    """The params file of ``params`` in ``tmp`` (one file per content)."""
    key = (str(tmp), json.dumps(params, sort_keys=True), header)
    if key not in _WRITTEN or not Path(_WRITTEN[key]).is_file():
        text = params_yaml_text(dict(params), header)
        path = tmp / f"overlay_{hashlib.sha1(text.encode()).hexdigest()[:12]}.yaml"
        path.write_text(text)
        _WRITTEN[key] = str(path)
    return _WRITTEN[key]


def _scenario_disturbance(scenario: Path, overrides: Mapping[str, Any]) -> DisturbanceParams:
    """The scenario's disturbance with a reading's ``disturbance_node`` overrides of the
    components it uses (a reading that only changes a component the scenario does not list
    leaves it unchanged, so such readings dedupe to one run)."""
    dist = load_disturbance_params([scenario])
    return dist.replace({k: v for k, v in overrides.items() if k.split(".")[0] in dist.names})


def _relevant(transforms: tuple[str, ...], dist: DisturbanceParams) -> tuple[str, ...]:
    """Drop transforms with nothing to act on (no lumped Delta / no gust in the scenario)."""
    keep = {"delta_on_u": "lumped" in dist.names, "gust_as_acceleration": "gust" in dist.names}
    return tuple(t for t in transforms if keep[t])


def plan(chosen: Sequence[Variant], root: Path, tmp: Path, duration: float | None):
    """(group jobs, index {(variant, case, law): (job number, vehicle number)}, overlays
    {variant: params})."""
    groups: dict[tuple, dict[str, Any]] = {}
    index: dict[tuple[str, str, str], tuple[tuple, int]] = {}
    overlays: dict[str, Any] = {}
    loaded: dict[tuple, tuple] = {}  # parsed params files (YAML parsing is slow)
    for var in chosen:
        params = var.params(root)
        overlays[var.name] = params
        vehicle_part = {k: v for k, v in params.items() if k in _PER_VEHICLE_NODES}
        vehicle_file = _write(tmp, vehicle_part, "reproduction audit: reference and disturbance")
        for case in CASES:
            scenario = node_param_files(case, "bstc", "reference_node", root)[0]
            if (case, vehicle_file) not in loaded:
                loaded[(case, vehicle_file)] = (
                    load_reference_params([scenario, vehicle_file]),
                    _scenario_disturbance(scenario, vehicle_part.get("disturbance_node", {})),
                )
            ref, dist = loaded[(case, vehicle_file)]
            vjob = VehicleJob(case, ref, dist, _relevant(var.transforms(), dist))
            for law in LAWS:
                part = {
                    k: v for k, v in params.items() if k in ("/**", "plant_node", f"{law}_node")
                }
                path = _write(tmp, part, f"reproduction audit: plant and {law}")
                if (case, law, path) not in loaded:
                    plant = load_plant(node_param_files(case, law, "plant_node", root, [path]))
                    ctrl_files = node_param_files(case, law, "controller", root, [path])
                    period = load_params(controller_class(law), ctrl_files).control_period
                    loaded[(case, law, path)] = (plant, period)
                plant, period = loaded[(case, law, path)]
                key = (law, json.dumps(part, sort_keys=True), repr(plant))
                g = groups.setdefault(
                    key,
                    {
                        "law": law,
                        "path": path,
                        "vehicles": [],
                        "period": period,
                        "dt": plant.dt,
                        "duration": duration or plant.duration,
                    },
                )
                if vjob not in g["vehicles"]:
                    g["vehicles"].append(vjob)
                index[(var.name, case, law)] = (key, g["vehicles"].index(vjob))
    keys = list(groups)
    jobs = []
    for key in keys:
        g = groups[key]
        steps = g["duration"] / g["period"]
        cost = steps * (1.0 + 0.15 * g["period"] / g["dt"]) * (1.0 + 0.2 * len(g["vehicles"]))
        jobs.append(GroupJob(g["law"], g["path"], str(root), duration, tuple(g["vehicles"]), cost))
    pos = {key: i for i, key in enumerate(keys)}
    return jobs, {k: (pos[key], i) for k, (key, i) in index.items()}, overlays


# -- evaluation --------------------------------------------------------------------------------


def rel_error(ours: float | None, paper: float) -> float | None:
    """(ours - paper) / paper; None when ours is undefined."""
    if ours is None or not math.isfinite(ours):
        return None
    return (ours - paper) / paper


def _ranked(values: Sequence[float | None]) -> bool:
    """values in LAWS order (pid, bsmc, bstc): the paper's ranking bstc < bsmc < pid."""
    if any(v is None for v in values):
        return False
    pid, bsmc, bstc = values
    return bstc < bsmc < pid


def _pairs(values: Sequence[float | None]) -> int:
    """How many of the paper's three pairs (bstc < bsmc, bsmc < pid, bstc < pid) hold."""
    pid, bsmc, bstc = values
    pairs = ((bstc, bsmc), (bsmc, pid), (bstc, pid))
    return sum(a is not None and b is not None and a < b for a, b in pairs)


def evaluate(var: Variant, runs: Mapping[str, Mapping[str, Mapping[str, Any]]]) -> dict:
    """Table 3 and Table 4 of one variant against the paper (runs[case][law] = metrics)."""
    measure = var.measure()
    key3 = {"stay": "z_band_entry_s", "first": "z_band_first_entry_s"}[measure["table3"]]
    suffix = {"whole": "", "after_gust": "_after_gust"}[measure["table4"]]
    t3 = {}
    for law in LAWS:
        ours = runs["case1_climb"][law][key3]
        t3[law] = {
            "ours": ours,
            "paper": PAPER_RISE_TIME_S[law],
            "rel": rel_error(ours, PAPER_RISE_TIME_S[law]),
            "diverged": not runs["case1_climb"][law]["finite"],
        }
    t4: dict[str, dict[str, Any]] = {}
    for law in LAWS:
        t4[law] = {}
        for ch in ANGLES:
            ours = runs["case2_gust"][law][f"{ch}_max_abs_error{suffix}"]
            paper = PAPER_MAX_ERROR_RAD[law][ch]
            t4[law][ch] = {
                "ours": ours,
                "paper": paper,
                "rel": rel_error(ours, paper),
                "diverged": not runs["case2_gust"][law]["finite"],
            }
    rels3 = [t3[law]["rel"] for law in LAWS]
    rels4 = [t4[law][ch]["rel"] for law in LAWS for ch in ANGLES]
    return {
        "measure": measure,
        "table3": t3,
        "table3_within": all(r is not None and abs(r) <= TOLERANCE for r in rels3),
        "table3_ranking": _ranked([t3[law]["ours"] for law in LAWS]),
        "table3_max_abs_rel": _max_abs(rels3),
        "table3_pairs": _pairs([t3[law]["ours"] for law in LAWS]),
        "table4": t4,
        "table4_within": all(r is not None and abs(r) <= TOLERANCE for r in rels4),
        "table4_ranking": all(_ranked([t4[law][ch]["ours"] for law in LAWS]) for ch in ANGLES),
        "table4_max_abs_rel": _max_abs(rels4),
        "table4_pairs": sum(_pairs([t4[law][ch]["ours"] for law in LAWS]) for ch in ANGLES),
        "table4_max_factor": _max_factor(
            [(t4[law][ch]["ours"], t4[law][ch]["paper"]) for law in LAWS for ch in ANGLES]
        ),
    }


def _max_factor(pairs: Sequence[tuple[float | None, float]]) -> float | None:
    """Largest max(ours/paper, paper/ours) over the entries (a log-scale distance; 1.1 is
    about 10 %); None if any entry is undefined or zero."""
    if any(o is None or o <= 0.0 for o, _ in pairs):
        return None
    return max(max(o / p, p / o) for o, p in pairs)


def _max_abs(rels: Sequence[float | None]) -> float | None:
    return None if any(r is None for r in rels) else max(abs(r) for r in rels)


def run_audit(
    chosen: Sequence[Variant],
    root: Path | None = None,
    duration: float | None = None,
    workers: Any = 1,
) -> dict[str, Any]:
    """Plan, simulate and evaluate ``chosen`` on ``workers`` (an int: local processes; or a
    quad_control.parallel backend); the JSON-able result (without timing)."""
    backend = as_backend(workers)
    own_root = root is None
    root = config_dir() if root is None else Path(root)
    with tempfile.TemporaryDirectory(prefix="reproduce_") as tmp:
        jobs, index, overlays = plan(chosen, root, Path(tmp), duration)
        order = sorted(range(len(jobs)), key=lambda i: -jobs[i].cost)
        ordered = [jobs[i] for i in order]
        if backend.name == "local":
            done = backend.map(simulate_group, ordered, describe=_group_label)
        else:  # other hosts: the generated file travels with its job, config/ is theirs
            shipped = [
                (replace(j, root=None if own_root else j.root), Path(j.overlay).read_text())
                for j in ordered
            ]
            done = backend.map(simulate_shipped, shipped, describe=lambda s: _group_label(s[0]))
    results = [None] * len(jobs)
    for i, res in zip(order, done, strict=True):
        results[i] = res
    out_variants = []
    factorial = []
    for var in chosen:
        runs: dict[str, dict[str, Any]] = {}
        timing = {}
        for case in CASES:
            runs[case] = {}
            for law in LAWS:
                j, v = index[(var.name, case, law)]
                runs[case][law] = results[j]["vehicles"][v]
                timing[law] = {
                    "plant_dt": results[j]["dt"],
                    "control_period": results[j]["control_period"],
                }
        if var.kind == "factorial":  # compact: the runs are those of the other entries
            factorial.append({"name": var.name, **evaluate(var, runs)})
            continue
        out_variants.append(
            {
                "name": var.name,
                "kind": var.kind,
                "description": var.description,
                "changed": [{"detail": r.detail, "reading": r.name} for r in var.changed],
                "overlay": overlays[var.name],
                "transforms": list(var.transforms()),
                "timing": timing,
                "runs": runs,
                **evaluate(var, runs),
            }
        )
    return {
        "paper": {"table3_s": PAPER_RISE_TIME_S, "table4_rad": PAPER_MAX_ERROR_RAD},
        "tolerance": TOLERANCE,
        "duration_s": duration,
        "simulated_s": sorted({round(r["steps"] * r["control_period"], 9) for r in results}),
        "groups": len(jobs),
        "vehicles": sum(len(j.vehicles) for j in jobs),
        "readings": [
            {
                "name": r.name,
                "detail": r.detail,
                "quote": r.quote,
                "how": r.how,
                "baseline": r.baseline,
                "transforms": list(r.transforms),
                "skip": r.skip,
            }
            for r in READINGS
        ],
        "variants": out_variants,
        "summary": summary(out_variants),
        "factorial": factorial,
        "factorial_summary": summary(factorial) if factorial else None,
    }


def _group_label(job: GroupJob) -> str:
    """A group job in failure messages: law, cases and vehicle count."""
    cases = "+".join(sorted({v.case for v in job.vehicles}))
    return f"controller {job.controller}, cases {cases}, {len(job.vehicles)} vehicles"


def simulate_shipped(shipped: tuple[GroupJob, str]) -> dict[str, Any]:
    """simulate_group of ``(job, text of its overlay file)`` on a host that lacks the file:
    the text is written to a temporary file there first."""
    job, text = shipped
    with tempfile.TemporaryDirectory(prefix="reproduce_") as tmp:
        path = Path(tmp) / "overlay.yaml"
        path.write_text(text)
        return simulate_group(replace(job, overlay=str(path)))


def summary(out_variants: Sequence[Mapping[str, Any]]) -> dict[str, list[str]]:
    """Names of the variants meeting each criterion."""

    def names(pred) -> list[str]:
        return [v["name"] for v in out_variants if pred(v)]

    return {
        "table3_within": names(lambda v: v["table3_within"]),
        "table3_ranking": names(lambda v: v["table3_ranking"]),
        "table3_both": names(lambda v: v["table3_within"] and v["table3_ranking"]),
        "table4_within": names(lambda v: v["table4_within"]),
        "table4_ranking": names(lambda v: v["table4_ranking"]),
        "table4_both": names(lambda v: v["table4_within"] and v["table4_ranking"]),
    }


# -- CLI -----------------------------------------------------------------------------------


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:
        """One line and exit 2 (naming the allowed options), instead of usage + message."""
        allowed = "|".join(sorted(k for k in self._option_string_actions if k.startswith("--")))
        self.exit(2, f"{self.prog}: error: {message}; allowed options {allowed}\n")


def _fail(prog: str, message: str) -> int:
    print(f"{prog}: error: {message}", file=sys.stderr)
    return 2


def main(argv: Sequence[str] | None = None) -> int:
    """CLI entry, see the module docstring."""
    prog = "python -m quad_control.reproduce"
    ap = _Parser(prog=prog, description=__doc__.splitlines()[0])
    ap.add_argument(
        "--out",
        type=Path,
        default=None,
        help="output folder (default runs/reproduce_<YYYYmmdd-HHMMSS>)",
    )
    ap.add_argument(
        "--readings", default="all", help="comma-separated variant names, or all (see --list)"
    )
    ap.add_argument(
        "--duration",
        default=None,
        help="simulated seconds per run (default: the scenario's, 20 s)",
    )
    ap.add_argument(
        "--workers", default=str(min(2, os.cpu_count() or 1)), help="worker processes (>= 1)"
    )
    add_backend_arguments(ap)
    ap.add_argument(
        "--factorial",
        action="store_true",
        help="also run every combination of one reading per detail (summary only)",
    )
    ap.add_argument("--list", action="store_true", help="print the variants and exit")
    args = ap.parse_args(argv)
    every = variants()
    names = [v.name for v in every]
    if args.list:
        for v in every:
            print(f"{v.name}\t{v.kind}\t{v.description}")
        return 0
    if args.readings == "all":
        chosen = every
    else:
        wanted = [w for w in args.readings.split(",") if w]
        bad = [w for w in wanted if w not in names]
        if bad or not wanted:
            return _fail(
                prog,
                f"argument --readings: {(bad or [''])[0]!r} is not allowed; "
                f"allowed all or a comma-separated list of {'|'.join(names)}",
            )
        chosen = [v for v in every if v.name in wanted]
    if args.factorial:
        have = {v.name for v in chosen}
        chosen = chosen + [v for v in factorial_variants() if v.name not in have]
    try:
        workers = int(args.workers)
        if workers < 1:
            raise ValueError
    except ValueError:
        return _fail(
            prog, f"argument --workers: {args.workers!r} is not allowed; allowed an integer >= 1"
        )
    duration = None
    if args.duration is not None:
        try:
            duration = float(args.duration)
            if not (math.isfinite(duration) and duration > 0.0):
                raise ValueError
        except ValueError:
            return _fail(
                prog,
                f"argument --duration: {args.duration!r} is not allowed; "
                "allowed a number of seconds > 0",
            )
    out = args.out or Path("runs") / f"reproduce_{time.strftime('%Y%m%d-%H%M%S')}"
    t0 = time.perf_counter()
    try:
        with make_backend(args.backend, workers, args.scheduler, args.connect_timeout) as be:
            audit = run_audit(chosen, duration=duration, workers=be)
            backend = be.describe()
    except ConfigError as exc:
        return _fail(prog, str(exc))
    except JobError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 1
    audit["wall_s"] = time.perf_counter() - t0
    audit["workers"] = workers
    audit["backend"] = backend
    command = " ".join([prog, *(sys.argv[1:] if argv is None else argv)])
    audit["command"] = command
    out.mkdir(parents=True, exist_ok=True)
    (out / "reproduce.json").write_text(json.dumps(audit, indent=1, sort_keys=True))
    (out / "reproduce.md").write_text(render(audit, command) + "\n")
    plot(audit, out / "reproduce.png")
    s = audit["summary"]
    print(
        f"Table 3 within 10 % and ranked: {name_list(s['table3_both'])}; "
        f"Table 4 within 10 % and ranked: {name_list(s['table4_both'])}"
    )
    print(
        f"wrote {out}/reproduce.md, reproduce.json, reproduce.png ({audit['wall_s']:.1f} s wall)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
