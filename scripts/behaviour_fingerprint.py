#!/usr/bin/env python3
"""Behaviour fingerprint of the tree it lives in: SHA-256 digests of every run's results.

    python scripts/behaviour_fingerprint.py --out FILE.json [--jobs N]
    python scripts/behaviour_fingerprint.py --out FILE.json --graph [--jobs N]
    python scripts/behaviour_fingerprint.py compare A.json B.json

In-process (default): every case (config/scenarios) x law (bstc, bsmc, pid and any other the
controller registry lists, marked ``new``) x plant profile (config/profiles) x overlay (none,
then each config/overlays file alone) is run by the in-process runner for the scenario's
duration. An entry holds the SHA-256, dtype and shape of each result array (t_ns, x, u, u_cmd,
ref, dist, saturated, status.*, euler_rates) and the study's metrics (compute_metrics over the
whole run and, with a gust, from the gust on; the actuator demand), floats as ``repr``. A
combination the config refuses is recorded with its refusal text.

``--graph``: every case x law on the paper profile, without overlay and with
``loop_delay``, run as the ROS graph by ``scripts/run_case.sh`` (lockstep, recorded). Per
recorded topic: the message count and SHA-256 digests of the messages (bag time stamp plus
CDR payload) as one stream and per block of :data:`BLOCK` messages. Measured wall-clock
fields (:data:`WALL_CLOCK_FIELDS`) are zeroed before hashing; wall-clock topics
(:data:`WALL_CLOCK_TYPES`, /diagnostics) are left out.

``compare`` prints one line per differing entry (a law marked ``new`` on the side that has
it and absent on the other is skipped) and exits 0 when equal, 1 when not, 2 on bad
arguments or unreadable files. Only APIs present both at commit 8c642b6 and after the
issue-13 redesign are used; modules are looked up at their new and old paths.
"""

from __future__ import annotations

import argparse
import fnmatch
import hashlib
import importlib
import json
import multiprocessing
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
#: The laws of commit 8c642b6; any other registered law is marked ``new``.
BASE_LAWS = ("bstc", "bsmc", "pid")
#: SimResult arrays hashed per in-process entry (plus ``status.<name>`` for every status).
ARRAYS = ("t_ns", "x", "u", "u_cmd", "ref", "dist", "saturated", "euler_rates")
#: The overlay of the graph part besides none (sensor_noise's /** noise section is refused
#: by plant_node at 8c642b6: "noise.position_std: unknown parameter").
GRAPH_OVERLAY = "loop_delay"
#: Tries of one graph run: a lockstep run on a loaded machine can time out (not a result).
GRAPH_ATTEMPTS = 2
#: Messages per block digest in the graph part (locates a difference inside a topic).
BLOCK = 1000
#: Bag message type -> fields measured in wall-clock time, zeroed before hashing.
WALL_CLOCK_FIELDS = {"quad_interfaces/msg/ControllerStatus": ("compute_time_us",)}
#: Bag message types published on a wall-clock timer (not per step), left out of the digests:
#: /diagnostics, recorded by default since issue 12.
WALL_CLOCK_TYPES = frozenset({"diagnostic_msgs/msg/DiagnosticArray"})
#: The study's chattering cut-off, Hz (quad_control.study.run_study's default).
CUTOFF_HZ = 20.0
NONE = "none"
#: Entry fields that describe the run, not its results.
UNCOMPARED = ("seconds", "new", "attempts", "retried_after")
FORMAT = 1


class Refused(Exception):
    """A combination the configuration refuses (its ConfigError)."""


def _module(*names: str) -> Any:
    """The first importable module of ``names`` (new location first)."""
    errors = []
    for name in names:
        try:
            return importlib.import_module(name)
        except ModuleNotFoundError as exc:
            errors.append(f"{name}: {exc}")
    raise ImportError("none of " + "; ".join(errors))


def _attr(modules: Sequence[str], attr: str) -> Any:
    """Attribute ``attr`` of the first of ``modules`` that imports and has it, else None."""
    for name in modules:
        try:
            mod = importlib.import_module(name)
        except ModuleNotFoundError:
            continue
        if hasattr(mod, attr):
            return getattr(mod, attr)
    return None


def scenario_module() -> Any:
    return _module("quad_control.core.scenario", "quad_control.experiments.scenario")


def runner_module() -> Any:
    return _module("quad_control.core.runner", "quad_control.experiments.runner")


def metrics_module() -> Any:
    return _module("quad_control.core.metrics", "quad_control.analysis.metrics")


def config_error() -> type[Exception]:
    """The project's ConfigError class (quad_common after the move, quad_sim before)."""
    cls = _attr(("quad_common.schema", "quad_sim.core.schema"), "ConfigError")
    if cls is None:
        raise ImportError("ConfigError not found in quad_common.schema nor quad_sim.core.schema")
    return cls


def law_names() -> list[str]:
    """BASE_LAWS, then every other law the controller registry lists (sorted)."""
    ctrl = _module("quad_control.core.controllers")
    registry: Iterable[str] = ()
    for attr in ("law_names", "registered_laws", "names"):
        fn = getattr(ctrl, attr, None)
        if callable(fn):
            registry = fn()
            break
    else:
        for attr in ("CONTROLLERS", "LAWS", "REGISTRY"):
            table = getattr(ctrl, attr, None)
            if table is not None:
                registry = table
                break
    names = [str(n) for n in registry]
    if not names:
        raise ImportError("quad_control.core.controllers lists no control law")
    return [*BASE_LAWS, *sorted(n for n in names if n not in BASE_LAWS)]


def combinations(laws: Sequence[str]) -> list[tuple[str, str, str, str]]:
    """(case, law, profile, overlay) of the in-process part, overlay ``none`` first."""
    scen = scenario_module()
    root = scen.config_dir()
    overlays = [NONE, *sorted(p.stem for p in (Path(root) / "overlays").glob("*.yaml"))]
    return [
        (case, law, profile, overlay)
        for case in scen.scenario_names(root)
        for law in laws
        for profile in scen.profile_names(root)
        for overlay in overlays
    ]


def entry_key(*parts: str) -> str:
    return "/".join(parts)


def _sha(array: Any) -> dict[str, Any]:
    import numpy as np

    a = np.ascontiguousarray(array)
    return {
        "sha256": hashlib.sha256(a.tobytes()).hexdigest(),
        "dtype": a.dtype.str,
        "shape": list(a.shape),
    }


def _value(v: Any) -> Any:
    """A metric as JSON: floats as repr (exact), None, bools, ints, strings unchanged."""
    if isinstance(v, bool) or v is None or isinstance(v, str):
        return v
    if isinstance(v, int):
        return int(v)
    return repr(float(v))


def _gust_window_start(setup: Any) -> float | None:
    """Gust start time, s, when the setup's disturbance has an enabled gust, else None."""
    params = setup.disturbance.params
    if hasattr(params, "gust_enabled"):
        return float(params.gust_start_time) if params.gust_enabled else None  # 8c642b6
    if callable(getattr(params, "get", None)):  # components: DisturbanceParams.get(name)
        gust = params.get("gust")
        return None if gust is None else float(gust.start_time)
    raise AttributeError(f"{type(params).__name__}: neither gust_enabled nor get('gust')")


def _study_metrics(setup: Any, res: Any) -> dict[str, Any]:
    """The metrics quad_control.study reports for one run (run_study's recipe)."""
    compute = metrics_module().compute_metrics
    out = {"run": compute(res.t, res.x, res.ref, res.u, cutoff_hz=CUTOFF_HZ)}
    demand = _attr(("quad_control.experiments.study", "quad_control.study"), "actuator_demand")
    if demand is not None:
        out["run"].update(demand(res.u, setup.vehicle))
    start = _gust_window_start(setup)
    if start is not None and start < res.t[-1]:
        out["after_gust"] = compute(
            res.t, res.x, res.ref, res.u, cutoff_hz=CUTOFF_HZ, window=(start, float(res.t[-1]))
        )
    return {part: {k: _value(v) for k, v in sorted(m.items())} for part, m in out.items()}


def inprocess_entry(job: tuple[str, str, str, str]) -> tuple[str, dict[str, Any]]:
    """Run one combination in process; its entry (key, fingerprint)."""
    case, law, profile, overlay = job
    entry: dict[str, Any] = {"new": law not in BASE_LAWS}
    started = time.perf_counter()
    try:
        overlays = () if overlay == NONE else (overlay,)
        try:
            setup = scenario_module().load_run(case, law, overlays=overlays, profile=profile)
        except config_error() as exc:
            raise Refused(str(exc)) from None
        res = runner_module().run(setup).vehicle(0)
        arrays = {name: _sha(getattr(res, name)) for name in ARRAYS}
        arrays.update({f"status.{n}": _sha(a) for n, a in sorted(res.status.items())})
        entry.update(status="ok", arrays=arrays, metrics=_study_metrics(setup, res))
    except Refused as exc:
        entry.update(status="refused", error=str(exc))
    except Exception as exc:  # noqa: BLE001 - recorded, so compare sees it
        entry.update(status="error", error=f"{type(exc).__name__}: {exc}")
    entry["seconds"] = round(time.perf_counter() - started, 3)
    return entry_key(*job), entry


# --------------------------------------------------------------------------- graph part


def _typestore() -> Any:
    """rosbags' Jazzy types plus this tree's quad_interfaces messages."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    types: dict[str, Any] = {}
    for path in sorted((ROOT / "src" / "quad_interfaces" / "msg").glob("*.msg")):
        types.update(
            get_types_from_msg(
                path.read_text(encoding="utf-8"), f"quad_interfaces/msg/{path.stem}"
            )
        )
    store.register(types)
    return store


def bag_digests(bag: Path, store: Any) -> dict[str, Any]:
    """Per topic: count, stream SHA-256 and per-block digests of (time stamp, payload)."""
    from rosbags.highlevel import AnyReader

    topics: dict[str, Any] = {}
    with AnyReader([bag], default_typestore=store) as reader:
        connections = [c for c in reader.connections if c.msgtype not in WALL_CLOCK_TYPES]
        for conn, stamp, raw in reader.messages(connections=connections):
            skip = WALL_CLOCK_FIELDS.get(conn.msgtype, ())
            if skip:
                msg = store.deserialize_cdr(raw, conn.msgtype)
                for name in skip:
                    setattr(msg, name, type(getattr(msg, name))(0))
                raw = store.serialize_cdr(msg, conn.msgtype)
            t = topics.setdefault(
                conn.topic,
                {
                    "type": conn.msgtype,
                    "n": 0,
                    "all": hashlib.sha256(),
                    "block": None,
                    "blocks": [],
                },
            )
            record = int(stamp).to_bytes(8, "little", signed=True) + len(raw).to_bytes(8, "little")
            t["all"].update(record)
            t["all"].update(raw)
            if t["n"] % BLOCK == 0:
                t["block"] = hashlib.sha256()
                t["blocks"].append(t["block"])
            t["block"].update(record)
            t["block"].update(raw)
            t["n"] += 1
    return {
        topic: {
            "type": t["type"],
            "count": t["n"],
            "sha256": t["all"].hexdigest(),
            "blocks": [b.hexdigest()[:16] for b in t["blocks"]],
        }
        for topic, t in sorted(topics.items())
    }


def graph_entry(job: tuple[str, str, str, str]) -> tuple[str, dict[str, Any]]:
    """Run one combination as the lockstep ROS graph; its entry (key, bag digests)."""
    case, law, profile, overlay = job
    entry: dict[str, Any] = {"new": law not in BASE_LAWS}
    started = time.perf_counter()
    cmd = [str(ROOT / "scripts" / "run_case.sh"), case, law, "--profile", profile]
    cmd += [] if overlay == NONE else ["--overlay", overlay]
    for attempt in range(1, GRAPH_ATTEMPTS + 1):
        entry["attempts"] = attempt
        with tempfile.TemporaryDirectory(prefix="fingerprint_") as tmp:
            bag = Path(tmp) / "bag"
            proc = subprocess.run(
                [*cmd, "--out", str(bag)], cwd=ROOT, capture_output=True, text=True, check=False
            )
            if proc.returncode != 0:
                lines = (proc.stderr or proc.stdout).strip().splitlines()
                entry.update(
                    status="error", error=f"exit {proc.returncode}: " + " | ".join(lines[-3:])
                )
                continue
            if "error" in entry:  # an earlier attempt failed (a start-up timeout under load)
                entry["retried_after"] = entry.pop("error")
            try:
                entry.update(status="ok", topics=bag_digests(bag, _typestore()))
            except Exception as exc:  # noqa: BLE001 - recorded, so compare sees it
                entry.update(status="error", error=f"{type(exc).__name__}: {exc}")
            break
    entry["seconds"] = round(time.perf_counter() - started, 3)
    return entry_key(*job), entry


def graph_combinations(laws: Sequence[str]) -> list[tuple[str, str, str, str]]:
    scen = scenario_module()
    return [
        (case, law, scen.DEFAULT_PROFILE, overlay)
        for case in scen.scenario_names()
        for law in laws
        for overlay in (NONE, GRAPH_OVERLAY)
    ]


# --------------------------------------------------------------------------- driver


def _warm() -> None:
    """Compile the numba kernels once per worker (one short run)."""
    scen = scenario_module()
    case = scen.scenario_names()[0]
    runner_module().run(scen.load_run(case, BASE_LAWS[0]), duration=0.01)


def _git(*args: str) -> str:
    proc = subprocess.run(["git", "-C", str(ROOT), *args], capture_output=True, text=True)
    return proc.stdout.strip() if proc.returncode == 0 else ""


def fingerprint(
    graph: bool, jobs: int, only: Sequence[str], log: Callable[[str], None]
) -> dict[str, Any]:
    """The fingerprint document of this tree (in-process or graph part)."""
    import quad_control

    source = Path(os.path.realpath(quad_control.__file__))
    if ROOT not in source.parents:
        raise SystemExit(
            f"behaviour_fingerprint: quad_control is imported from {source}, not from {ROOT} "
            "(source this tree's scripts/env.sh)"
        )
    laws = law_names()
    todo = graph_combinations(laws) if graph else combinations(laws)
    if only:
        todo = [j for j in todo if any(fnmatch.fnmatchcase(entry_key(*j), p) for p in only)]
    fn = graph_entry if graph else inprocess_entry
    log(
        f"behaviour_fingerprint: {len(todo)} {'graph' if graph else 'in-process'} runs, "
        f"{jobs} jobs, laws {','.join(laws)}"
    )
    started = time.perf_counter()
    entries: dict[str, Any] = {}
    ctx = multiprocessing.get_context("fork")
    workers = max(1, min(jobs, len(todo)))
    init = None if graph else _warm
    with ctx.Pool(workers, initializer=init) as pool:
        for i, (key, entry) in enumerate(pool.imap(fn, todo, chunksize=1), 1):
            entries[key] = entry
            note = f": {entry['error']}" if entry["status"] == "error" else ""
            log(f"  [{i}/{len(todo)}] {key}: {entry['status']} ({entry['seconds']:.1f} s){note}")
    seconds = time.perf_counter() - started
    log(f"behaviour_fingerprint: {len(todo)} runs in {seconds:.1f} s")
    return {
        "format": FORMAT,
        "kind": "graph" if graph else "inprocess",
        "commit": _git("rev-parse", "HEAD"),
        "dirty_files": len(_git("status", "--porcelain", "--untracked-files=no").splitlines()),
        "laws": laws,
        "only": list(only),
        "runs": len(todo),
        "seconds": round(seconds, 1),
        "entries": entries,
    }


def _leaves(value: Any, prefix: str = "") -> dict[str, Any]:
    """Flatten nested dicts into {"a.b.c": leaf}; lists stay leaves."""
    if not isinstance(value, dict):
        return {prefix: value}
    out: dict[str, Any] = {}
    for k, v in value.items():
        out.update(_leaves(v, f"{prefix}.{k}" if prefix else str(k)))
    return out


def _block_note(a: dict[str, Any], b: dict[str, Any], path: str) -> str:
    """For a topic's differing digests: the first block of BLOCK messages that differs."""
    if not path.startswith("topics.") or not path.endswith(".sha256"):
        return ""
    topic = path[len("topics.") : -len(".sha256")]
    ba = _leaves(a).get(f"topics.{topic}.blocks") or []
    bb = _leaves(b).get(f"topics.{topic}.blocks") or []
    for i, (x, y) in enumerate(zip(ba, bb)):
        if x != y:
            return f" (first differing messages {i * BLOCK}..{(i + 1) * BLOCK - 1})"
    return ""


def compare(a: dict[str, Any], b: dict[str, Any]) -> list[str]:
    """One line per differing entry (empty: equal). Entries marked new on the side that has
    them and absent on the other are skipped."""
    lines = []
    if a.get("kind") != b.get("kind"):
        lines.append(f"kind: {a.get('kind')!r} != {b.get('kind')!r}")
    ea, eb = a.get("entries", {}), b.get("entries", {})
    for key in sorted(set(ea) | set(eb)):
        if key not in eb:
            if not ea[key].get("new"):
                lines.append(f"{key}: only in A")
            continue
        if key not in ea:
            if not eb[key].get("new"):
                lines.append(f"{key}: only in B")
            continue
        la = _leaves({k: v for k, v in ea[key].items() if k not in UNCOMPARED})
        lb = _leaves({k: v for k, v in eb[key].items() if k not in UNCOMPARED})
        diff = []
        for path in sorted(set(la) | set(lb)):
            if path.endswith(".blocks"):
                continue
            if path not in la or path not in lb:
                diff.append(f"{path} only in {'A' if path in la else 'B'}")
            elif la[path] != lb[path]:
                what = path if path.endswith(".sha256") else f"{path} {la[path]!r} != {lb[path]!r}"
                diff.append(what + _block_note(ea[key], eb[key], path))
        if diff:
            lines.append(f"{key}: " + "; ".join(diff))
    return lines


def _load(path: str) -> dict[str, Any]:
    try:
        doc = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise SystemExit(f"behaviour_fingerprint: {path}: {exc}") from None
    if not isinstance(doc, dict) or not isinstance(doc.get("entries"), dict):
        raise SystemExit(f"behaviour_fingerprint: {path}: not a fingerprint (no entries)")
    return doc


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # exit 2 with one line
        self.exit(2, f"{self.prog}: error: {message}\n")


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["compare"]:
        parser = _Parser(prog="behaviour_fingerprint.py compare")
        parser.add_argument("a")
        parser.add_argument("b")
        args = parser.parse_args(argv[1:])
        try:
            a, b = _load(args.a), _load(args.b)
        except SystemExit as exc:
            print(exc, file=sys.stderr)
            return 2
        lines = compare(a, b)
        for line in lines:
            print(line)
        ea, eb = a["entries"], b["entries"]
        new = sum(1 for k in set(ea) ^ set(eb) if (ea.get(k) or eb.get(k)).get("new"))
        verdict = f"{len(lines)} differing" if lines else "equal"
        print(
            f"{verdict}: {len(set(ea) & set(eb))} entries on both sides, {new} of a new law "
            "on one side only (skipped)",
            file=sys.stderr,
        )
        return 1 if lines else 0
    parser = _Parser(prog="behaviour_fingerprint.py", description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", required=True, help="fingerprint JSON to write")
    parser.add_argument("--graph", action="store_true", help="the ROS graph part instead")
    parser.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="worker processes")
    parser.add_argument("--only", action="append", default=[], help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.jobs < 1:
        parser.error(f"--jobs: {args.jobs} is out of range; allowed [1, inf)")
    out = Path(args.out)
    if not out.parent.is_dir():
        parser.error(f"--out: {out.parent} is not a directory")
    doc = fingerprint(args.graph, args.jobs, args.only, lambda s: print(s, file=sys.stderr))
    out.write_text(json.dumps(doc, indent=1, sort_keys=True) + "\n", encoding="utf-8")
    bad = [k for k, e in doc["entries"].items() if e["status"] == "error"]
    for key in bad:
        print(f"error: {key}: {doc['entries'][key]['error']}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
