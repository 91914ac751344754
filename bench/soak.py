"""Soak: a long real-time closed loop (issues 6 and 16). A benchmark, not a test.

    python bench/soak.py [--duration 600] [--controller bstc] [--case case2_gust]
                         [--config default|rt|rt500|500|lat|rtlat|rt500lat]...
                         [--rt-priority N]
                         [--monitor raw|objects] [--warmup S] [--out DIR] [--domain-id N]

Runs, one configuration after the other in the same invocation (so that they share the
machine's load), ``scripts/run_case.sh CASE CONTROLLER --mode realtime --duration S`` (plant on
a wall timer at the control period, recorder on) with the options of each ``--config``
(:data:`CONFIGS`; default: ``default`` only; ``--config default --config rt500`` measures
the default configuration side by side with the real-time one), and next to it, on the same
ROS domain, a monitor node that timestamps every ``state`` message on arrival. Every 2 s it
samples the resident memory (VmRSS) of every node process of the run. Per configuration it
prints (and at the end one table of all of them):

- steps on time (the goal figure): the plant's own count, periods whose start state was
  published at its own tick (not a late step) and whose held input answered that state
  (not a stale input), out of all steps; late steps, stale inputs and failsafe steps beside it;
- arrival: ``state`` arrival time at the monitor (CLOCK_REALTIME, the clock of the stamps
  under ``clock.mode: publish``) minus the state's stamp, p50 / p99 / max (ms), and the arrival
  interval minus the control period, |.| p50 / p99 / max (ms): the plant's tick jitter plus
  the DDS hop and the monitor's own scheduling, an upper bound of the loop's jitter;
- memory per process: VmRSS at the first state, after ``--warmup`` s of the run and at the
  end (MiB), and the slope after the warm-up (MiB/min, least squares);
- messages lost: sequence gaps per topic in the bag (``quad_control.bagio.read_run``);
- the load average (1 min) at the start and at the end of each run.
The monitor (``--monitor raw``, default) takes CDR bytes on an EventsExecutor at SCHED_RR
priority ``--rt-priority`` where this process may set it (the reference nodes' priority in
``rt`` runs; the same monitor for every configuration; the runs themselves keep their own
scheduling), so that it keeps up and its own scheduling does not dominate the arrival
figures. ``--monitor objects`` is the issue-6 monitor (message objects, the default executor,
SCHED_OTHER): on a loaded machine it lags behind 1 kHz, and the plant's state writer holds
every sample it has not acknowledged (the memory growth of the issue-6 soak). Needs the
built workspace (``. scripts/env.sh``). Exit code 0; 2 for a bad argument; run_case.sh's
on a failed run.
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from quad_control.analysis.cli import _Parser  # one-line argument errors, exit 2
from quad_control.core.controllers import law_names

ROOT = Path(__file__).resolve().parents[1]
#: run_case.sh options of each named configuration (``{rt}``: --rt-priority's value).
CONFIGS: dict[str, tuple[str, ...]] = {
    "default": (),
    "rt": ("--rt-priority", "{rt}"),
    "500": ("--overlay", "realtime_500hz"),
    "rt500": ("--rt-priority", "{rt}", "--overlay", "realtime_500hz"),
    # the same with a CPU latency request of 0 us held for the run (idle CPUs poll, no halt)
    "lat": ("--cpu-latency", "0"),
    "rtlat": ("--rt-priority", "{rt}", "--cpu-latency", "0"),
    "rt500lat": ("--rt-priority", "{rt}", "--overlay", "realtime_500hz", "--cpu-latency", "0"),
}
NODE_RE = re.compile(r"(plant_node|reference_node|disturbance_node|recorder_node|[a-z0-9]+_node)")
SAMPLE_EVERY = 2.0  # s between two VmRSS samples
#: run_case.sh --match-timeout: start-up wait of every node for its peers, s (the default 30 s
#: ran out for the recorder once at load 20: the plant's imports and numba compilation, niced).
MATCH_TIMEOUT_S = 120


def session_pids(sid: int) -> dict[int, str]:
    """pid -> command name of every process whose session id is ``sid``."""
    out = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            stat = Path(f"/proc/{entry}/stat").read_text()
        except OSError:
            continue
        name = stat[stat.index("(") + 1 : stat.rindex(")")]
        fields = stat[stat.rindex(")") + 2 :].split()
        if int(fields[3]) == sid:
            out[int(entry)] = name
    return out


def rss_mib(pid: int) -> float | None:
    """VmRSS of ``pid``, MiB (None once it is gone)."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def node_label(pid: int) -> str | None:
    """The node executable a process runs (``plant_node``, ``bstc_node``, ...), or None."""
    try:
        cmd = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
    except OSError:
        return None
    if "ros2run" in cmd or cmd.startswith("chrt") or cmd.startswith("nice"):
        return None  # the wrappers: only the node's own python process
    m = NODE_RE.search(cmd)
    return m.group(1) if m else None


def load1() -> float:
    """1-minute load average."""
    return os.getloadavg()[0]


def set_monitor_priority(priority: int | None) -> str:
    """SCHED_RR ``priority`` for this process's threads created from now on, where allowed;
    returns a text for the report."""
    if priority is None:
        return "SCHED_OTHER"
    try:
        os.sched_setscheduler(0, os.SCHED_RR, os.sched_param(priority))
    except OSError as exc:
        return f"SCHED_OTHER (SCHED_RR refused: {exc.strerror})"
    return f"SCHED_RR {priority}"


@dataclass
class Result:
    """One configuration's figures (units in the field names)."""

    name: str
    load: tuple[float, float]
    period_s: float
    steps: int = 0
    on_time: int = 0
    late: int = 0
    stale: int = 0
    failsafe: int = 0
    latency_ms: tuple[float, float, float] = (np.nan, np.nan, np.nan)
    jitter_ms: tuple[float, float, float] = (np.nan, np.nan, np.nan)
    states_seen: int = 0
    memory: dict[str, tuple[float, float, float, float]] = field(default_factory=dict)
    lost: dict[str, int] = field(default_factory=dict)
    summary: str = ""

    @property
    def on_time_pct(self) -> float:
        return 100.0 * self.on_time / max(self.steps, 1)


def memory_figures(
    pts: list[tuple[float, float]], warmup: float
) -> tuple[float, float, float, float]:
    """(RSS at the first state, after ``warmup`` s, at the end: MiB; slope after the warm-up:
    MiB/min) of one process's (run time s, MiB) samples."""
    t = np.array([a for a, _ in pts])
    m = np.array([b for _, b in pts])
    late = t >= warmup
    first = m[late][0] if late.any() else m[-1]
    slope = np.polyfit(t[late] / 60.0, m[late], 1)[0] if late.sum() >= 3 else np.nan
    return float(m[0]), float(first), float(m[-1]), float(slope)


def percentiles(values: np.ndarray) -> tuple[float, float, float]:
    """p50, p99, max of ``values`` (nan when empty)."""
    if values.size == 0:
        return (np.nan, np.nan, np.nan)
    p50, p99 = np.percentile(values, (50, 99))
    return float(p50), float(p99), float(values.max())


def run_one(name: str, args: argparse.Namespace, out: Path) -> Result | int:
    """One soak of configuration ``name``: its :class:`Result`, or run_case.sh's exit code."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.experimental import EventsExecutor

    from quad_common.conversions import stamp_ns
    from quad_common.qos import LOOP_QOS
    from quad_common.raw import unpack_state
    from quad_control.bagio import read_run
    from quad_interfaces.msg import QuadState

    node = rclpy.create_node(f"soak_monitor_{name}")
    arrivals: list[int] = []  # CLOCK_REALTIME ns
    stamps: list[int] = []

    def on_state(raw: bytes) -> None:
        arrivals.append(time.time_ns())
        stamps.append(unpack_state(raw)[0])

    def on_state_msg(msg: QuadState) -> None:
        arrivals.append(time.time_ns())
        stamps.append(stamp_ns(msg.header.stamp))

    if args.monitor == "raw":
        node.create_subscription(QuadState, "state", on_state, LOOP_QOS, raw=True)
        ex = EventsExecutor()
    else:  # the issue-6 monitor: message objects, the default executor
        node.create_subscription(QuadState, "state", on_state_msg, LOOP_QOS)
        ex = SingleThreadedExecutor()
    ex.add_node(node)
    stop = threading.Event()

    def spin() -> None:
        while not stop.is_set():
            ex.spin_once(timeout_sec=0.05)

    spinner = threading.Thread(target=spin, daemon=True)
    spinner.start()
    extra = [a.format(rt=args.rt_priority) for a in CONFIGS[name]]
    # The run's own scheduling is its configuration's: not the monitor's (inherited).
    cmd = [
        *(["chrt", "-o", "0"] if os.sched_getscheduler(0) != os.SCHED_OTHER else []),
        str(ROOT / "scripts" / "run_case.sh"),
        args.case,
        args.controller,
        "--mode",
        "realtime",
        "--duration",
        str(args.duration),
        "--domain-id",
        str(args.domain_id),
        "--out",
        str(out),
        "--match-timeout",
        str(MATCH_TIMEOUT_S),
        *extra,
    ]
    load0 = load1()
    proc = subprocess.Popen(
        cmd,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(proc.stdout), daemon=True)
    reader.start()
    samples: dict[str, list[tuple[float, float]]] = {}
    labels: dict[int, str] = {}  # pid -> node (a wrapper that exec'd into it is relabelled)
    t_first = None
    while proc.poll() is None:
        if t_first is None and arrivals:
            t_first = time.monotonic()
        if t_first is not None:
            now = time.monotonic() - t_first
            for pid in session_pids(proc.pid):
                label = labels.get(pid) or node_label(pid)
                mem = rss_mib(pid) if label else None
                if label and mem is not None:
                    labels[pid] = label
                    samples.setdefault(label, []).append((now, mem))
            print(f"\rsoak {name}: {now:6.0f} s, {len(arrivals)} states", end="", file=sys.stderr)
        time.sleep(SAMPLE_EVERY)
    print(file=sys.stderr)
    reader.join(30)
    stop.set()
    spinner.join(5)
    node.destroy_node()
    text = "".join(lines)
    if proc.returncode != 0:
        print(text)
        print(f"soak: {name}: run_case.sh exited {proc.returncode}", file=sys.stderr)
        return proc.returncode
    m = re.search(r"(\d+) steps of ([0-9.e-]+) s", text)
    res = Result(name, (load0, load1()), float(m.group(2)) if m else 1e-3)
    summary = re.search(r"done: .*", text)
    res.summary = summary.group(0) if summary else "no summary line"
    for attr, pattern in (
        ("late", r"late steps (\d+)"),
        ("stale", r"stale inputs (\d+)"),
        ("failsafe", r"failsafe steps (\d+)"),
        ("steps", r"on time \d+ of (\d+) steps"),
        ("on_time", r"on time (\d+) of"),
    ):
        found = re.search(pattern, res.summary)
        setattr(res, attr, int(found.group(1)) if found else 0)
    arr, st = np.asarray(arrivals, dtype=np.int64), np.asarray(stamps, dtype=np.int64)
    res.states_seen = int(np.unique(st).size)
    res.latency_ms = percentiles((arr - st) / 1e6)
    res.jitter_ms = percentiles(np.abs(np.diff(arr) / 1e9 - res.period_s) * 1e3)
    res.memory = {k: memory_figures(v, args.warmup) for k, v in sorted(samples.items())}
    run = read_run(out)
    res.lost = {t: lo.lost for t, lo in run.loss.items()}
    return res


def report(res: Result, args: argparse.Namespace) -> None:
    """The figures of one configuration, one line each."""
    print(
        f"soak [{res.name}] {args.case} {args.controller}, real time, {args.duration:g} s, "
        f"exchange period {res.period_s * 1e3:g} ms, load average {res.load[0]:.1f} -> "
        f"{res.load[1]:.1f}"
    )
    print(
        f"  steps on time: {res.on_time} of {res.steps} ({res.on_time_pct:.2f} %); late steps "
        f"{res.late}, stale inputs {res.stale}, failsafe steps {res.failsafe}"
    )
    lat, jit = res.latency_ms, res.jitter_ms
    print(
        f"  state arrival - stamp: p50 {lat[0]:.3f} ms, p99 {lat[1]:.3f} ms, max {lat[2]:.3f} "
        f"ms; |interval - {res.period_s * 1e3:g} ms|: p50 {jit[0]:.3f} ms, p99 {jit[1]:.3f} "
        f"ms, max {jit[2]:.3f} ms ({res.states_seen} states seen)"
    )
    for label, (m0, mw, m1, slope) in res.memory.items():
        print(
            f"  memory {label}: {m0:.1f} MiB at the first state, {mw:.1f} after "
            f"{args.warmup:g} s, {m1:.1f} at the end (growth {m1 - m0:+.1f} / {m1 - mw:+.1f} "
            f"MiB, slope {slope:+.3f} MiB/min after the warm-up)"
        )
    print(f"  messages lost (bag sequence gaps): {res.lost}")
    print(f"  plant: {res.summary}")


def table(results: list[Result]) -> None:
    """All configurations side by side (markdown, for docs/performance.md)."""
    print(
        "| config | period ms | load | on time | late | stale | failsafe "
        "| arrival-stamp p99 / max ms | plant RSS growth MiB | lost |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in results:
        plant = r.memory.get("plant_node", (np.nan,) * 4)
        print(
            f"| {r.name} | {r.period_s * 1e3:g} | {r.load[0]:.1f}-{r.load[1]:.1f} | "
            f"{r.on_time_pct:.2f} % | {r.late} | {r.stale} | {r.failsafe} | "
            f"{r.latency_ms[1]:.2f} / {r.latency_ms[2]:.1f} | {plant[2] - plant[0]:+.1f} | "
            f"{sum(r.lost.values())} |"
        )


def main(argv: list[str] | None = None) -> int:
    p = _Parser(prog="bench/soak.py", description=__doc__.split("\n")[0])
    p.add_argument("--duration", type=float, default=600.0, help="s (default 600)")
    p.add_argument("--controller", default="bstc", choices=law_names())
    p.add_argument("--case", default="case2_gust")
    p.add_argument(
        "--config",
        action="append",
        choices=sorted(CONFIGS),
        help="configuration to run (repeatable, run in order; default: default)",
    )
    p.add_argument(
        "--rt-priority",
        type=int,
        default=20,
        help="SCHED_RR priority of the rt configurations (run_case.sh --rt-priority) and of "
        "the monitor, 1..98 (default 20: above the tests' real-time graphs, chrt -r 10)",
    )
    p.add_argument(
        "--monitor",
        choices=("raw", "objects"),
        default="raw",
        help="raw (default): CDR bytes, EventsExecutor, SCHED_RR --rt-priority; objects: the "
        "issue-6 monitor (message objects, default executor, SCHED_OTHER), a reader that lags "
        "behind 1 kHz on a loaded machine",
    )
    p.add_argument("--warmup", type=float, default=10.0, help="s of run time (default 10)")
    p.add_argument("--out", default=None, help="bag parent directory (default: a temp dir)")
    p.add_argument("--domain-id", type=int, default=int(os.environ.get("ROS_DOMAIN_ID", 77)))
    args = p.parse_args(argv)
    if not 1 <= args.rt_priority <= 98:
        p.error(f"--rt-priority: {args.rt_priority} is not allowed; allowed 1..98")
    if not 0.0 < args.duration <= 86400.0:
        p.error(f"--duration: {args.duration:g} is not allowed; allowed (0, 86400] s")
    if not 0.0 <= args.warmup < args.duration:
        p.error(f"--warmup: {args.warmup:g} is not allowed; allowed [0, duration) s")
    configs = args.config or ["default"]

    import rclpy
    from rclpy.signals import SignalHandlerOptions

    parent = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="soak_"))
    os.environ["ROS_DOMAIN_ID"] = str(args.domain_id)
    os.environ["PYTHONUNBUFFERED"] = "1"
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    monitor = set_monitor_priority(args.rt_priority if args.monitor == "raw" else None)
    print(f"soak: monitor {args.monitor}, scheduling {monitor}; bags under {parent}")
    rclpy.init(domain_id=args.domain_id, signal_handler_options=SignalHandlerOptions.NO)
    results = []
    try:
        for i, name in enumerate(configs):
            res = run_one(name, args, parent / f"{i}_{name}")
            if isinstance(res, int):
                return res
            report(res, args)
            results.append(res)
    finally:
        rclpy.try_shutdown()
    table(results)
    return 0


if __name__ == "__main__":
    sys.exit(main())
