"""Composed mode: the node graph's own node classes in one process, on one EventsExecutor.

``python -m quad_control.composed CASE CONTROLLER [options]`` (entry point
``quad_control composed_run``, wrapper ``scripts/run_composed.sh``) runs plant, reference,
disturbance, controller and recorder -- the very classes of ``quad_sim.nodes`` and
``quad_control.nodes``, with their lockstep protocol unchanged -- in one process, so every
message of a step is a same-process DDS delivery instead of a cross-process wake-up.

Parameters: each node reads exactly the values it would read as its own process from
``quad_control.core.scenario.node_param_files`` (merged in file order with
``quad_common.schema.params_for_node``, the ``/**`` vehicle section included for the nodes
that read vehicle.yaml) plus the run settings ``scripts/run_case.sh`` adds (time mode,
control period, state-subscriber count, recorder output). They are written as one ROS
params file with one section per node and given to ``rclpy.init``: ROS applies a section
only to the node of that name, so no node sees another's parameters.

``--nodes`` runs a subset (e.g. ``plant,recorder`` on one host and
``reference,disturbance,controller`` on another, see docs/deployment.md). A process with the
plant ends when the plant finishes; one without it runs until SIGINT/SIGTERM. Shutdown
mirrors run_case.sh: publishers first take their last look (``drain``: a schedule node polls
the plant's progress once more, so the blocks published ahead of the end do not depend on
timing) and wait until their last messages are acknowledged, the recorder then drains and
closes its bag. Exit code: 0 done, 1 runtime failure, 2 bad
configuration (``quad_common.node_common.EXIT_*``).

Recording: when this process holds every node (the default), the recorder does not subscribe:
it taps the other nodes' publishers in-process (``RecorderNode.tap``: each published message
is also written into the bag, the same bytes with the same header-stamp bag time), which
saves one DDS delivery and one executor callback per recorded message; the bag content is
the multi-process run's (test/ros/test_composed.py). ``--recorder-subscribe`` records over
DDS subscriptions instead, as the recorder process of run_case.sh does (and as a process
with only some of the nodes always does). ``--recorder-thread`` (implies subscribing) gives
the recorder its own EventsExecutor in a second thread.

``--timing FILE`` writes the wall time (int64 ns, steady clock) of every state publication
of the plant to an ``.npy`` file: consecutive differences are the lockstep step latency
(bench/scale.py).
"""

from __future__ import annotations

import argparse
import signal
import sys
import tempfile
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from quad_common.schema import ConfigError, params_for_node
from quad_control.core.controllers import CONTROLLERS, controller_class
from quad_control.core.controllers.base import load_params
from quad_control.core.scenario import node_param_files

#: Composable nodes in start order (run_case.sh's order: the plant last).
NODE_KEYS = ("recorder", "reference", "disturbance", "controller", "plant")
STORAGES = ("mcap", "sqlite3")
MODES = ("lockstep", "realtime")
#: Subscribers of ``state`` besides the recorder: controller, reference, disturbance.
STATE_PEERS = 3


def node_name(key: str, law: str) -> str:
    """ROS node name of composable node ``key`` (``controller`` -> ``<law>_node``)."""
    return f"{law}_node" if key == "controller" else f"{key}_node"


def run_parameters(
    case: str,
    law: str,
    *,
    overlays: Sequence[str] = (),
    profile: str = "paper",
    mode: str = "lockstep",
    duration: float | None = None,
    out: str = "",
    storage: str = "mcap",
    record: bool = True,
    tap: bool = False,
) -> dict[str, dict[str, Any]]:
    """``{node name: {dotted parameter: value}}`` for every node of one run.

    The same files and run settings as ``scripts/run_case.sh`` (the multi-process graph);
    ``duration`` (s) overrides the scenario's. ``tap``: the recorder taps the publishers
    (then it is not one of the plant's state subscribers). ConfigError for a bad case, law
    or overlay.
    """
    if mode not in MODES:
        raise ConfigError(f"mode: {mode!r} is not allowed; allowed {'|'.join(MODES)}")
    if storage not in STORAGES:
        raise ConfigError(f"storage: {storage!r} is not allowed; allowed {'|'.join(STORAGES)}")
    if duration is not None and not (np.isfinite(duration) and duration > 0.0):
        raise ConfigError(f"duration: {duration!r} is out of range; allowed (0, inf) s")
    ctrl = node_name("controller", law)
    files = {
        name: node_param_files(case, law, name, overlays=overlays, profile=profile)
        for name in ("plant_node", "reference_node", "disturbance_node", ctrl)
    }
    period = load_params(controller_class(law), files[ctrl]).control_period
    values = {name: params_for_node(paths, name) for name, paths in files.items()}
    subscribers = STATE_PEERS + int(record and not tap)
    values["plant_node"].update(
        {"mode": mode, "control_period": period, "lockstep.state_subscribers": subscribers}
    )
    if duration is not None:
        values["plant_node"]["duration"] = float(duration)
    values["reference_node"]["control_period"] = period
    values["disturbance_node"]["control_period"] = period
    values["recorder_node"] = {"output": out, "storage": storage}
    return values


def write_params_file(values: dict[str, dict[str, Any]], path: Path) -> Path:
    """Write ``values`` as a ROS params file, one ``<node>: ros__parameters:`` section each."""
    doc = {
        name: {
            "ros__parameters": {
                k: list(v) if isinstance(v, tuple) else v for k, v in params.items()
            }
        }
        for name, params in values.items()
    }
    path.write_text(yaml.safe_dump(doc, sort_keys=True), encoding="utf-8")
    return path


def make_node(key: str, law: str, tap: bool = False) -> Any:
    """Construct the graph's node class for ``key`` (imports rclpy; needs rclpy.init);
    ``tap``: a recorder that taps publishers instead of subscribing."""
    if key == "plant":
        from quad_sim.nodes.plant_node import PlantNode

        return PlantNode()
    if key == "disturbance":
        from quad_sim.nodes.disturbance_node import DisturbanceNode

        return DisturbanceNode()
    if key == "reference":
        from quad_control.nodes.reference_node import ReferenceNode

        return ReferenceNode()
    if key == "controller":
        from quad_control.nodes.controller_node import ControllerNode

        return ControllerNode(law)
    from quad_control.nodes.recorder_node import RecorderNode

    return RecorderNode(subscribe=not tap)


class StepTimer:
    """Records the steady-clock time of every state publication of a PlantNode (ns).

    Wraps the node instance's ``_publish_state`` (the class is not changed); the buffer is
    preallocated for ``steps + 1`` entries so the hot path only stores an int.
    """

    def __init__(self, plant: Any) -> None:
        self.times = np.zeros(plant.steps + 1, dtype=np.int64)
        self.count = 0
        publish = plant._publish_state
        clock = time.perf_counter_ns

        def timed() -> None:
            publish()
            if self.count < self.times.size:
                self.times[self.count] = clock()
                self.count += 1

        plant._publish_state = timed

    def save(self, path: Path) -> None:
        """Write the recorded times (int64 ns) to ``path`` (.npy)."""
        np.save(path, self.times[: self.count])


class _ExecutorThread:
    """A second EventsExecutor spun in a thread (``--recorder-thread``): the recorder's bag
    writing (segment closes with fsync, up to ~100 ms here) then no longer stalls the
    lockstep loop, as it does not in the multi-process graph. The node's callbacks run only
    in that thread until :meth:`stop` returns."""

    def __init__(self, node: Any) -> None:
        from rclpy.experimental import EventsExecutor

        self.executor = EventsExecutor()
        self.executor.add_node(node)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, name="recorder", daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while not self._stop.is_set():
            self.executor.spin_once(timeout_sec=0.05)

    def stop(self) -> Any:
        """Stop spinning (joins the thread); returns the executor for the final drain."""
        self._stop.set()
        self._thread.join()
        return self.executor


def run(
    keys: Sequence[str],
    law: str,
    params_file: Path,
    timing: Path | None = None,
    recorder_thread: bool = False,
    tap: bool = False,
) -> int:
    """Run nodes ``keys`` of one graph in this process until done; returns the exit code.
    ``recorder_thread``: the recorder on its own executor thread (default: one executor);
    ``tap``: the recorder taps the other nodes' publishers (module docstring)."""
    import rclpy
    from rclpy.experimental import EventsExecutor
    from rclpy.signals import SignalHandlerOptions

    from quad_common.node_common import EXIT_CONFIG, EXIT_FAILURE, EXIT_OK, close_nodes

    stop = {"signal": None}

    def on_signal(signum: int, _frame: Any) -> None:
        stop["signal"] = signum

    rclpy.init(
        args=["composed", "--ros-args", "--params-file", str(params_file)],
        signal_handler_options=SignalHandlerOptions.NO,
    )
    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    nodes: dict[str, Any] = {}
    timer: StepTimer | None = None
    side: _ExecutorThread | None = None
    code = EXIT_OK
    try:
        try:
            for key in NODE_KEYS:
                if key in keys:
                    nodes[key] = make_node(key, law, tap)
            if tap:
                for key, node in nodes.items():
                    if key != "recorder":
                        nodes["recorder"].tap(node)
        except ConfigError as exc:
            print(f"error: {exc}", file=sys.stderr, flush=True)
            code = EXIT_CONFIG
            return code
        if timing is not None and "plant" in nodes:
            timer = StepTimer(nodes["plant"])
        executor = EventsExecutor()
        for key, node in nodes.items():
            if not (recorder_thread and key == "recorder"):
                executor.add_node(node)
        if recorder_thread and "recorder" in nodes:
            side = _ExecutorThread(nodes["recorder"])
        main_node = nodes.get("plant")

        def failed() -> Any:
            return next(
                (
                    n
                    for n in nodes.values()
                    if n.finished.done() and n.finished.result() != EXIT_OK
                ),
                None,
            )

        while stop["signal"] is None and failed() is None:
            if main_node is not None and main_node.finished.done():
                break
            if main_node is not None:
                executor.spin_until_future_complete(main_node.finished, timeout_sec=0.1)
            else:
                executor.spin_once(timeout_sec=0.1)
        bad = failed()
        if bad is not None:
            code = bad.finished.result()
        elif main_node is not None and main_node.finished.done():
            code = main_node.finished.result()
        elif main_node is not None:
            code = EXIT_FAILURE  # stopped by a signal before the plant finished
        # Publishers first (their last look, e.g. a schedule node's final poll of the plant's
        # progress, as a node process does at its stop signal; then a bounded wait for
        # acknowledgements), the recorder last. Without the drain the reference's last block
        # ahead was in the bag or not, by timing (test_composed).
        for key, node in nodes.items():
            if key != "recorder":
                node.drain(executor)
                node.before_exit(node.get_parameter("graph.ack_timeout").value)
        if side is not None:
            executor = side.stop()
            side = None
        if "recorder" in nodes:
            nodes["recorder"].drain(executor)
            nodes["recorder"].before_exit(0.0)
    except KeyboardInterrupt:
        code = EXIT_FAILURE
    except BaseException:
        code = EXIT_FAILURE  # the exit code of a teardown that hangs while this propagates
        raise
    finally:
        if side is not None:
            side.stop()
        if timer is not None and timing is not None:
            timer.save(timing)
        close_nodes("composed_run", code, list(reversed(nodes.values())))
    return code


def parse_nodes(text: str) -> list[str]:
    """``--nodes`` value -> node keys (ConfigError naming the allowed ones)."""
    keys = [k.strip() for k in text.split(",") if k.strip()]
    bad = [k for k in keys if k not in NODE_KEYS]
    if bad or not keys:
        raise ConfigError(
            f"nodes: {text!r} is not allowed; allowed a comma-separated subset "
            f"of {','.join(NODE_KEYS)}"
        )
    return keys


def main(argv: Sequence[str] | None = None) -> int:
    """CLI (see the module docstring); returns the exit code."""
    parser = argparse.ArgumentParser(prog="composed_run", description=__doc__.splitlines()[0])
    parser.add_argument("case", help="scenario, config/scenarios/<case>.yaml")
    parser.add_argument("controller", choices=sorted(CONTROLLERS))
    parser.add_argument("--out", default="", help="bag directory (default: runs/<...>)")
    parser.add_argument("--mode", default="lockstep", help="lockstep|realtime")
    parser.add_argument("--duration", type=float, help="simulated time, s")
    parser.add_argument("--storage", default="mcap", help="mcap|sqlite3")
    parser.add_argument("--profile", default="paper", help="plant profile: paper|physical")
    parser.add_argument(
        "--overlay",
        action="append",
        default=[],
        help="config/overlays/<name>.yaml applied last (repeatable)",
    )
    parser.add_argument("--no-record", action="store_true", help="run without the recorder")
    parser.add_argument(
        "--nodes",
        default=",".join(NODE_KEYS),
        help=f"nodes in this process, subset of {','.join(NODE_KEYS)}",
    )
    parser.add_argument("--timing", type=Path, help="write state publication times (.npy)")
    parser.add_argument(
        "--recorder-thread",
        action="store_true",
        help="spin the recorder on its own executor thread (subscribing)",
    )
    parser.add_argument(
        "--recorder-subscribe",
        action="store_true",
        help="record over DDS subscriptions, not by tapping the publishers",
    )
    args = parser.parse_args(argv)
    try:
        keys = parse_nodes(args.nodes)
        record = not args.no_record
        if not record:
            keys = [k for k in keys if k != "recorder"]
        out = args.out
        if "recorder" in keys:
            if not out:
                stamp = time.strftime("%Y%m%d-%H%M%S")
                out = f"runs/{args.case}_{args.controller}_{args.mode}_composed_{stamp}"
            out = str(Path(out).resolve())
        tap = (
            "recorder" in keys
            and set(NODE_KEYS) <= set(keys)
            and not (args.recorder_thread or args.recorder_subscribe)
        )
        values = run_parameters(
            args.case,
            args.controller,
            overlays=args.overlay,
            profile=args.profile,
            mode=args.mode,
            duration=args.duration,
            out=out,
            storage=args.storage,
            record=record,
            tap=tap,
        )
    except ConfigError as exc:
        print(f"composed_run: {exc}", file=sys.stderr, flush=True)
        return 2
    with tempfile.TemporaryDirectory(prefix="quad-composed-") as tmp:
        params = write_params_file(values, Path(tmp) / "composed.yaml")
        code = run(keys, args.controller, params, args.timing, args.recorder_thread, tap)
    if "recorder" in keys:
        print(f"bag: {out}", flush=True)
    return code


if __name__ == "__main__":
    sys.exit(main())
