"""Scale bench: the same closed loop four ways, side by side in one run (not a test).

Rows (case 1, 1 kHz plant and control, recorder on for every ROS row):

* in-process runner -- ``quad_control.core.runner.run_closed_loop``, no DDS;
* composed lockstep -- all five nodes in one process on one EventsExecutor
  (``quad_control.composed``; the recorder taps the publishers in-process);
* the same with ``--recorder-subscribe`` (the recorder subscribes over DDS, as in its own
  process) and without recording (``--no-record``: what the loop alone costs);
* multi-process lockstep -- the same five node classes, one process each
  (``composed_run --nodes <one node>`` per process: run_case.sh's layout, the recorder at
  nice 10, reference and disturbance at nice 5);
* multi-host lockstep (veth) -- plant + recorder in one network namespace, reference +
  disturbance + controller in another, over a veth pair (``scripts/netns_lockstep.sh``;
  needs root, else the row says why it is missing).

Step latency = wall time between two consecutive steps: for the ROS rows the interval
between two state publications of the plant (one full lockstep round trip: state out,
reference/disturbance/control in, integrate), for the runner the interval between two
``Plant.step`` calls. Real-time factor = simulated time / wall time over the same steps
(start-up excluded). Prints one markdown table and the machine's load average.

    python bench/scale.py [--duration 5.0] [--controller bstc] [--domain-id 140]
    python bench/scale.py --floor [--repeat 2] [--duration 5.0] [--rev REV]
    python bench/scale.py --cpu [--duration 5.0] [--rev REV]
    (any of them) [--cpu-latency US]

``--floor`` (issue 16) measures, in one run, the raw two-process round-trip floor
(``bench/dds_pingpong.py``'s raw CDR exchanges/s, one plant <-> controller exchange per step,
as many exchanges as the graph rows have steps), the multi-process lockstep graph with the
recorder and the composed graph (recorder tapping the publishers), ``--repeat`` times in that
order, and prints steps/s and each graph row's share of the floor measured in the same round
(the mean of the floor measured just before and just after it). ``--rev REV`` runs every
graph row twice per round, first with the Python packages of git revision REV (extracted
from git, searched first on PYTHONPATH: messages and config stay the installed ones), then
with this tree's: before and after in one run, under the same load, and says whether the
two bags of each row hold the same messages bit for bit (and, where they do not, as across
the reference and disturbance blocks of interface version 2, whether they decode to the same
run: ``read_run``'s arrays bit for bit). ``--cpu`` prints the
CPU per lockstep step of each process of the multi-process row (a run of ``--duration`` s
minus one of a fifth of it, divided by the steps between: start-up cancels out).
"""

from __future__ import annotations

import argparse
import io
import os
import signal
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
CASE = "case1_climb"
NODES = ("recorder", "reference", "disturbance", "controller", "plant")
#: Niceness of the multi-process row's nodes off the critical path (run_case.sh's).
NICENESS = {"recorder": 10, "reference": 5, "disturbance": 5}


def stats(times_ns: np.ndarray, period_s: float) -> dict[str, float]:
    """RTF, steps/s and latency percentiles (us) of consecutive step times (ns)."""
    d = np.diff(times_ns.astype(np.int64)) / 1e3
    wall = (times_ns[-1] - times_ns[0]) / 1e9
    return {
        "steps": float(d.size),
        "rtf": d.size * period_s / wall,
        "rate": d.size / wall,
        "p50": float(np.percentile(d, 50)),
        "p99": float(np.percentile(d, 99)),
        "max": float(d.max()),
    }


def in_process(controller: str, duration: float) -> dict[str, float]:
    """The runner with its plant's ``step`` timed (instance wrapper; the runner unchanged)."""
    from quad_control.core.runner import run_closed_loop
    from quad_control.core.scenario import load_run

    setup = load_run(CASE, controller)
    run_closed_loop(setup, duration=0.01)  # kernels loaded outside the timing
    steps = round(duration / setup.control_period)
    times = np.zeros(steps, dtype=np.int64)
    count = [0]
    step = setup.plant.step
    clock = time.perf_counter_ns

    def timed(*args, **kwargs):
        out = step(*args, **kwargs)
        times[count[0]] = clock()
        count[0] += 1
        return out

    setup.plant.step = timed
    run_closed_loop(setup, duration=duration)
    return stats(times[: count[0]], setup.control_period)


def env_with_pythonpath(pythonpath: str = "", **extra: str) -> dict[str, str]:
    """This process's environment plus ``extra``, with ``pythonpath`` (package sources, e.g.
    a ``--rev`` revision's from :func:`rev_pythonpath`) searched first when given."""
    env = dict(os.environ, **extra)
    if pythonpath:
        env["PYTHONPATH"] = os.pathsep.join(p for p in (pythonpath, env.get("PYTHONPATH")) if p)
    return env


def _env(domain_id: int, log: Path, pythonpath: str = "") -> dict[str, str]:
    """The row's environment; ``pythonpath``: package sources searched first (``--rev``)."""
    env = env_with_pythonpath(
        pythonpath, ROS_DOMAIN_ID=str(domain_id), PYTHONUNBUFFERED="1", ROS_LOG_DIR=str(log)
    )
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    return env


#: Python packages of the workspace (``src/<pkg>/<pkg>``) that ``--rev`` takes from git.
PACKAGES = ("quad_common", "quad_control", "quad_sim")


def rev_pythonpath(rev: str, tmp: Path) -> str:
    """The Python packages of git revision ``rev`` extracted under ``tmp``: the PYTHONPATH
    that runs a row with that revision's node code (messages and config as installed)."""
    dest = tmp / "rev"
    paths = [f"src/{p}/{p}" for p in PACKAGES]
    archive = subprocess.run(
        ["git", "-C", str(ROOT), "archive", rev, *paths], capture_output=True, check=True
    ).stdout
    with tarfile.open(fileobj=io.BytesIO(archive)) as tar:
        tar.extractall(dest, filter="data")
    path = os.pathsep.join(str(dest / "src" / p) for p in PACKAGES)
    # Compile (and cache) that code's numba kernels once, in one process: five node
    # processes compiling them at once outlast the graph's 30 s start-up wait on 2 cores.
    warm = "from quad_control.core.runner import run_closed_loop as r; "
    warm += "from quad_control.core.scenario import load_run as l; "
    warm += f"[r(l({CASE!r}, c), duration=0.01) for c in ('bstc', 'bsmc', 'pid')]"
    env = env_with_pythonpath(path)
    subprocess.run([sys.executable, "-c", warm], env=env, check=True, capture_output=True)
    return path


def _check(proc: subprocess.Popen, what: str, timeout: float) -> None:
    try:
        out, _ = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, _ = proc.communicate()
        raise RuntimeError(f"{what}: timed out") from None
    if proc.returncode != 0:
        raise RuntimeError(f"{what}: exit {proc.returncode}: {out[-2000:]}")


def _timed_script(
    script: str,
    what: str,
    controller: str,
    duration: float,
    tmp: Path,
    tag: str,
    domain_id: int,
    extra: tuple[str, ...] = (),
    pythonpath: str = "",
) -> np.ndarray:
    """Run ``scripts/SCRIPT CASE CONTROLLER --timing`` (a lockstep run that writes the
    plant's state publication times) to exit 0; returns those times (ns)."""
    timing = tmp / f"{tag}.npy"
    argv = [str(ROOT / "scripts" / script), CASE, controller, "--duration", repr(duration)]
    argv += ["--out", str(tmp / f"{tag}_bag"), "--timing", str(timing)]
    argv += ["--domain-id", str(domain_id), *extra]
    proc = subprocess.Popen(
        argv,
        env=_env(domain_id, tmp / f"log_{tag}", pythonpath),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    _check(proc, what, 300 + 20 * duration)
    return np.load(timing)


def composed(
    controller: str,
    duration: float,
    tmp: Path,
    domain_id: int,
    extra: tuple[str, ...] = (),
    pythonpath: str = "",
) -> np.ndarray:
    """All nodes in one process; returns the plant's state publication times (ns)."""
    tag = "composed" + "".join(extra).replace("-", "_")
    return _timed_script(
        "run_composed.sh", "composed", controller, duration, tmp, tag, domain_id, extra, pythonpath
    )


def _wait_cpu(proc: subprocess.Popen, what: str, timeout: float) -> float:
    """Reap ``proc`` (its output goes to a file) within ``timeout`` s; returns the CPU it
    used, user + system s (``os.wait4``: the process and its reaped children)."""
    deadline = time.monotonic() + timeout
    while True:
        pid, status, usage = os.wait4(proc.pid, os.WNOHANG)
        if pid:
            proc.returncode = os.waitstatus_to_exitcode(status)
            return usage.ru_utime + usage.ru_stime
        if time.monotonic() > deadline:
            os.kill(proc.pid, signal.SIGKILL)
            os.wait4(proc.pid, 0)
            raise RuntimeError(f"{what}: timed out")
        time.sleep(0.05)


def multi_process(
    controller: str,
    duration: float,
    tmp: Path,
    domain_id: int,
    pythonpath: str = "",
    cpu: dict[str, float] | None = None,
) -> np.ndarray:
    """One process per node (the plant last, niceness as run_case.sh starts them); ``cpu``
    receives each node's CPU s (start-up included)."""
    timing = tmp / "multi.npy"
    base = [
        str(ROOT / "scripts" / "run_composed.sh"),
        CASE,
        controller,
        "--duration",
        repr(duration),
        "--out",
        str(tmp / "multi_bag"),
        "--domain-id",
        str(domain_id),
    ]
    env = _env(domain_id, tmp / "log_m", pythonpath)
    used = {} if cpu is None else cpu

    def start(node: str, *extra: str) -> subprocess.Popen:
        with open(tmp / f"{node}.log", "w") as log:
            nice = ["nice", "-n", str(NICENESS[node])] if node in NICENESS else []
            return subprocess.Popen(
                [*nice, *base, "--nodes", node, *extra],
                env=env,
                stdout=log,
                stderr=subprocess.STDOUT,
            )

    others = {node: start(node) for node in NODES if node != "plant"}
    try:
        plant = start("plant", "--timing", str(timing))
        # Generous: a first start compiles the numba kernels (--rev code: in every process).
        used["plant"] = _wait_cpu(plant, "multi-process plant", 900 + 20 * duration)
        if plant.returncode != 0:
            tail = (tmp / "plant.log").read_text()[-2000:]
            raise RuntimeError(f"multi-process plant: exit {plant.returncode}: {tail}")
    finally:
        for node, proc in reversed(others.items()):  # recorder (first started) stops last
            # os.kill, not proc.send_signal: that polls, and a reaped child has no rusage.
            os.kill(proc.pid, signal.SIGINT)
            try:
                used[node] = _wait_cpu(proc, node, 60)
            except RuntimeError:
                pass  # killed and reaped
    return np.load(timing)


def cpu_rows(controller: str, duration: float, domain_id: int, rev: str | None) -> int:
    """``--cpu``: CPU per lockstep step of each process of the multi-process graph with the
    recorder: (CPU of a ``duration`` run - CPU of a ``duration / 5`` run) / the steps between
    (start-up cancels out); with ``rev`` also for that revision's code."""
    steps = round(duration / 0.001)
    short = duration / 5
    print(
        f"case {CASE}, {controller}, multi-process lockstep + recorder; CPU us per step = "
        f"(CPU of {duration:g} s - CPU of {short:g} s simulated) / {steps - round(steps / 5)}"
        f" steps; start: {machine_line()}\n"
    )
    order = ("plant", "controller", "reference", "disturbance", "recorder")
    print(f"| code | {' | '.join(order)} | all | steps/s ({duration:g} s run) |")
    print("|---|" + "---|" * (len(order) + 2))
    with tempfile.TemporaryDirectory(prefix="quad-cpu-") as name:
        codes = [("this tree", "")]
        if rev is not None:
            codes.insert(0, (rev, rev_pythonpath(rev, Path(name))))
        for i, (code, path) in enumerate(codes):
            runs = []
            for length in (short, duration):
                tmp = Path(name) / f"{i}_{length:g}"
                tmp.mkdir()
                used: dict[str, float] = {}
                times = multi_process(controller, length, tmp, domain_id, path, used)
                runs.append((used, stats(times, 1e-3)))
            (short_cpu, _), (long_cpu, long_stats) = runs
            per_step = {
                n: (long_cpu[n] - short_cpu[n]) / (steps - round(steps / 5)) * 1e6 for n in order
            }
            cells = " | ".join(f"{per_step[n]:.0f}" for n in order)
            total = sum(per_step.values())
            print(f"| {code} | {cells} | {total:.0f} | {long_stats['rate']:.0f} |", flush=True)
    print(f"\nend: {machine_line()}")
    return 0


def multi_host(controller: str, duration: float, tmp: Path, domain_id: int) -> np.ndarray:
    """Plant + recorder | reference + disturbance + controller in two namespaces (veth)."""
    return _timed_script(
        "netns_lockstep.sh", "multi-host", controller, duration, tmp, "netns", domain_id
    )


def cpu_pressure() -> str:
    """``; CPU pressure (some) avg60 X %`` from /proc/pressure/cpu where the kernel has it:
    the share of time runnable tasks waited for a core (other load on the machine)."""
    try:
        line = Path("/proc/pressure/cpu").read_text().splitlines()[0]
    except (OSError, IndexError):
        return ""
    fields = dict(f.split("=") for f in line.split()[1:])
    return f"; CPU pressure (some) avg60 {fields.get('avg60', '?')} %"


def machine_line() -> str:
    """Load average, cores and CPU pressure, for the table's caption."""
    load = " ".join(f"{v:.1f}" for v in os.getloadavg())
    return f"load average {load} on {os.cpu_count()} cores{cpu_pressure()}"


def floor_rows(
    controller: str, duration: float, domain_id: int, repeat: int, rev: str | None
) -> int:
    """``--floor``: raw floor, multi-process + recorder, composed, floor again, ``repeat``
    rounds (with ``rev``: each graph row with that revision's code first, then with this
    tree's); one markdown table (steps/s, share of the round's floor)."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from dds_pingpong import raw_floor

    steps = round(duration / 0.001)
    print(
        f"case {CASE}, {controller}, 1 kHz lockstep, {duration:g} s simulated per graph row, "
        f"floor: raw CDR ping-pong of {steps} exchanges; start: {machine_line()}\n"
    )
    print("| round | row | code | steps/s | share of the floor | p50 step us | p99 step us |")
    print("|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory(prefix="quad-floor-") as name:
        codes = [("this tree", "")]
        if rev is not None:
            codes.insert(0, (rev, rev_pythonpath(rev, Path(name))))
        graphs = [
            (label, code, fn, path)
            for label, fn in (
                ("multi-process lockstep + recorder", multi_process),
                ("composed lockstep + recorder (tap)", composed),
            )
            for code, path in codes
        ]
        notes: list[str] = []
        for r in range(1, repeat + 1):
            before = raw_floor(steps, domain_id)
            results = []
            bags: dict[str, list[Path]] = {}
            for i, (label, code, fn, path) in enumerate(graphs):
                tmp = Path(name) / f"round{r}_{i}"
                tmp.mkdir()
                try:
                    times = fn(controller, duration, tmp, domain_id, pythonpath=path)
                    results.append((label, code, stats(times, 1e-3)))
                    bags.setdefault(label, []).extend(tmp.glob("*_bag"))
                except RuntimeError as exc:
                    results.append((label, code, f"failed: {exc}"))
            after = raw_floor(steps, domain_id)
            floor = (before + after) / 2
            print(
                f"| {r} | raw floor (before / after) | | {before:.0f} / {after:.0f} | 100 % | | |"
            )
            for label, code, res in results:
                if isinstance(res, str):
                    print(f"| {r} | {label} | {code} | {res} | | | |")
                else:
                    print(
                        f"| {r} | {label} | {code} | {res['rate']:.0f} | "
                        f"{100 * res['rate'] / floor:.0f} % | {res['p50']:.0f} | "
                        f"{res['p99']:.0f} |"
                    )
            if rev is not None:
                for label, pair in bags.items():
                    if len(pair) == 2:  # both codes ran
                        notes.append(f"round {r}, {label}: {same_bags(*pair)}")
            sys.stdout.flush()
    print("", *notes, sep="\n")
    print(f"\nend: {machine_line()}")
    return 0


#: RunData arrays two decodings of one run must share, bit for bit.
RUN_ARRAYS = ("t_ns", "x", "euler_rates", "ref", "u", "saturated", "dist")


def run_differences(a: object, b: object, ignore: tuple[str, ...] = ()) -> list[str]:
    """The arrays of two RunData (RUN_ARRAYS, then ``status.<key>``) that are not the same
    bits (dtype, shape and bytes; None only equals None), less those named in ``ignore``."""

    def bits(v: object) -> object:
        return None if v is None else (v.dtype.str, v.shape, v.tobytes())

    pairs = [(f, getattr(a, f), getattr(b, f)) for f in RUN_ARRAYS]
    sa, sb = a.status or {}, b.status or {}
    pairs += [(f"status.{k}", sa.get(k), sb.get(k)) for k in sorted(set(sa) | set(sb))]
    return [name for name, x, y in pairs if name not in ignore and bits(x) != bits(y)]


def same_runs(old: Path, new: Path) -> str:
    """Whether two bags decode to the same run (``read_run``'s arrays but the measured
    compute time), bit for bit: the comparison across a message change such as the
    reference in blocks (interface version 2)."""
    from quad_control.bagio import read_run

    differ = run_differences(read_run(old), read_run(new), ignore=("status.compute_time_us",))
    if differ:
        return f"decoded runs differ on {', '.join(differ)}"
    return f"decoded runs identical, bit for bit ({', '.join(RUN_ARRAYS)}, status)"


def same_bags(old: Path, new: Path) -> str:
    """Whether two bags hold the same messages: per topic the count and SHA-256 of (bag
    time, payload) as scripts/behaviour_fingerprint.py digests them (wall-clock topics and
    fields left out)."""
    sys.path.insert(0, str(ROOT / "scripts"))
    from behaviour_fingerprint import bag_digests

    from quad_control.bagio import typestore

    a, b = bag_digests(old, typestore()), bag_digests(new, typestore())
    differ = [t for t in sorted(set(a) | set(b)) if a.get(t) != b.get(t)]
    if differ:
        return f"bags differ on {', '.join(differ)}; {same_runs(old, new)}"
    counts = ", ".join(f"{t} {d['count']}" for t, d in a.items())
    return f"bags identical, bit for bit, on every topic ({counts})"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=5.0, help="simulated s per row")
    parser.add_argument("--controller", default="bstc")
    parser.add_argument("--domain-id", type=int, default=140)
    parser.add_argument(
        "--floor", action="store_true", help="the graph against the raw DDS floor (issue 16)"
    )
    parser.add_argument("--repeat", type=int, default=2, help="--floor: rounds")
    parser.add_argument(
        "--cpu", action="store_true", help="CPU per step of each multi-process node"
    )
    parser.add_argument(
        "--rev", help="--floor/--cpu: also run the graph rows with this git revision's code"
    )
    parser.add_argument(
        "--cpu-latency",
        type=int,
        metavar="US",
        help="hold a CPU latency request of US us for the whole bench (/dev/cpu_dma_latency, "
        "as run_case.sh --cpu-latency; every row and the floor alike)",
    )
    args = parser.parse_args()
    if args.repeat < 1:
        parser.error(f"--repeat: {args.repeat} is not allowed; allowed >= 1")
    latency = None
    if args.cpu_latency is not None:
        if not 0 <= args.cpu_latency <= 2_000_000_000:
            parser.error(
                f"--cpu-latency: {args.cpu_latency} is not allowed; allowed 0..2000000000"
            )
        try:
            latency = open("/dev/cpu_dma_latency", "wb", buffering=0)  # noqa: SIM115 - held
        except OSError as exc:
            parser.error(f"--cpu-latency: /dev/cpu_dma_latency cannot be written: {exc.strerror}")
        latency.write(args.cpu_latency.to_bytes(4, "little", signed=True))
        print(f"cpu latency request: {args.cpu_latency} us held for the bench")
    from quad_common.domain_lock import try_lock_domain

    # Held for the whole run: the row scripts (children) accept a domain an ancestor locked,
    # so the five multi-process nodes share it, and no other run takes it meanwhile.
    lock = try_lock_domain(args.domain_id)
    if lock is None:
        print(
            f"scale.py: --domain-id {args.domain_id} is in use by another run; "
            "allowed a free id (1-232)",
            file=sys.stderr,
        )
        return 2
    if args.cpu:
        return cpu_rows(args.controller, args.duration, args.domain_id, args.rev)
    if args.floor:
        return floor_rows(args.controller, args.duration, args.domain_id, args.repeat, args.rev)
    period = 0.001
    rows: list[tuple[str, str, dict[str, float] | str]] = []
    rows.append(("in-process runner", "1, no DDS", in_process(args.controller, args.duration)))
    with tempfile.TemporaryDirectory(prefix="quad-scale-") as name:
        tmp = Path(name)
        for label, procs, fn in (
            ("composed lockstep (recorder tapping the publishers)", "1", composed),
            (
                "composed lockstep, recorder subscribing over DDS",
                "1",
                lambda *a: composed(*a, extra=("--recorder-subscribe",)),
            ),
            (
                "composed lockstep, no recorder (reference)",
                "1",
                lambda *a: composed(*a, extra=("--no-record",)),
            ),
            ("multi-process lockstep", "5", multi_process),
            ("multi-host lockstep (veth)", "2 (1 per namespace)", multi_host),
        ):
            if fn is multi_host and os.geteuid() != 0:
                rows.append((label, procs, "not run: network namespaces need root"))
                continue
            try:
                rows.append(
                    (
                        label,
                        procs,
                        stats(fn(args.controller, args.duration, tmp, args.domain_id), period),
                    )
                )
            except RuntimeError as exc:
                rows.append((label, procs, f"failed: {exc}"))
    print(
        f"case {CASE}, {args.controller}, 1 kHz plant and control, {args.duration:g} s "
        f"simulated per row, recorder on in every ROS row but the no-recorder one; load average "
        f"{' '.join(f'{v:.1f}' for v in os.getloadavg())} on {os.cpu_count()} cores"
        f"{cpu_pressure()}\n"
    )
    print(
        "| mode | processes | real-time factor | steps/s | p50 step us | p99 step us | "
        "max step us |"
    )
    print("|---|---|---|---|---|---|---|")
    for label, procs, r in rows:
        if isinstance(r, str):
            print(f"| {label} | {procs} | {r} | | | | |")
        else:
            print(
                f"| {label} | {procs} | {r['rtf']:.2f} | {r['rate']:.0f} | {r['p50']:.0f} | "
                f"{r['p99']:.0f} | {r['max']:.0f} |"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
