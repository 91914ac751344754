"""bstc_node / bsmc_node / pid_node: one controller node class, three entry points.

Subscribes ``state`` (QuadState) and ``reference`` (AttitudeAltitudeReference), publishes
``control_input`` (ControlInput) and ``controller_status`` (ControllerStatus), both stamped
with the state they answer. Messages are buffered by stamp: the law runs once it holds the
state *and* the reference stamped t_k (``update(t_k, x_meas, ref)``, t_k = stamp / 1e9);
when a newer state is answerable, older waiting states are skipped (counted). The
measurement passes through the seeded sensor-noise model (``noise.*``, off by default),
exactly as in the in-process runner.

Parameters: the law's gains (live-tunable: validated with the schema in the on-set callback,
applied with ``Controller.set_gains`` in the post-set one; a rejected change keeps the
running gains), ``vehicle.*`` (the controller's model, read-only), ``noise.*`` (read-only),
``graph.*``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from quad_control.core.controllers import CONTROLLERS, controller_class
from quad_control.core.controllers.base import make_params
from quad_interfaces.msg import (
    AttitudeAltitudeReference,
    ControlInput,
    ControllerStatus,
    QuadState,
)
from quad_sim.conversions import (
    MODE_FALLBACK,
    MODE_NOMINAL,
    pack_input,
    pack_status,
    seconds,
    unpack_reference,
    unpack_state,
)
from quad_sim.core.noise import NOISE_SCHEMA, SensorNoise, make_noise_params
from quad_sim.core.schema import Field
from quad_sim.core.vehicle import VEHICLE_SCHEMA, make_vehicle
from quad_sim.nodes.common import GRAPH_SCHEMA, GraphNode, graph_group, main_for
from quad_sim.qos import LOOP_QOS
from quad_sim.ros_params import NodeParameters, ParamGroup


def parameter_schemas() -> dict[str, list[tuple[str, Sequence[Field], bool]]]:
    """Parameters of the three controller nodes, for docs/interfaces.md."""
    return {
        f"{name}_node": [
            (f"{name} gains (config/{name}.yaml)", cls.schema, True),
            ("vehicle model (config/vehicle.yaml, `/**`)", VEHICLE_SCHEMA, False),
            ("sensor noise", NOISE_SCHEMA, False),
            ("graph", GRAPH_SCHEMA, False),
        ]
        for name, cls in CONTROLLERS.items()
    }


class ControllerNode(GraphNode):
    """Runs one control law of the registry on the messages of the graph."""

    def __init__(self, law: str) -> None:
        cls = controller_class(law)
        super().__init__(f"{law}_node")
        self.law = law
        self.par = NodeParameters(
            self,
            [
                ParamGroup(
                    "gains", cls.schema, lambda v: make_params(cls, v), apply=self._set_gains
                ),
                ParamGroup("vehicle", VEHICLE_SCHEMA, make_vehicle),
                ParamGroup("noise", NOISE_SCHEMA, make_noise_params),
                graph_group(),
            ],
        )
        self.controller = cls(self.par.params["gains"], self.par.params["vehicle"])
        self.noise = SensorNoise(self.par.params["noise"])
        # Compile the numba kernels now, not inside the plant's step timeout at step 0.
        self.controller.update(0.0, np.zeros((1, 16)), np.zeros((1, 12)))
        self.controller.reset()
        self.rng = self.noise.make_rng()
        graph = self.par.params["graph"]

        self.input_pub = self.create_publisher(ControlInput, "control_input", LOOP_QOS)
        self.status_pub = self.create_publisher(ControllerStatus, "controller_status", LOOP_QOS)
        self.flush_on_exit(self.input_pub, self.status_pub)
        # raw: the hot path takes and sends CDR bytes (quad_sim.conversions.pack_*/unpack_*)
        self.ref_sub = self.create_subscription(
            AttitudeAltitudeReference, "reference", self._on_reference, LOOP_QOS, raw=True
        )
        self.state_sub = None
        self._refs: dict[int, np.ndarray] = {}
        self._states: dict[int, np.ndarray] = {}
        self._last_ns = -1
        self.sequence = 0
        self.skipped = 0
        self._ref_row = np.empty((1, 12))
        self.when_connected(
            [
                (
                    "topic 'reference': no publisher matched (reference_node not running?)",
                    lambda: self.ref_sub.get_publisher_count() >= 1,
                ),
                (
                    "topic 'control_input': no subscriber matched (plant_node not running?)",
                    lambda: self.input_pub.get_subscription_count() >= 1,
                ),
            ],
            timeout=graph["graph.match_timeout"],
            settle=graph["graph.settle_time"],
            on_ready=self._subscribe_state,
        )

    def _set_gains(self, params: Any) -> None:
        self.controller.set_gains(params)

    def _subscribe_state(self) -> None:
        self.state_sub = self.create_subscription(
            QuadState, "state", self._on_state, LOOP_QOS, raw=True
        )
        self.get_logger().info("reference and control_input matched; following state")

    def _on_reference(self, raw: bytes) -> None:
        t_ns, ref = unpack_reference(raw)
        if t_ns > self._last_ns:
            self._refs[t_ns] = ref
            self._answer()

    def _on_state(self, raw: bytes) -> None:
        t_ns, x = unpack_state(raw)
        if t_ns > self._last_ns:
            self._states[t_ns] = x
            self._answer()

    def _answer(self) -> None:
        ready = [t for t in self._states if t in self._refs]
        if not ready:
            return
        t_ns = max(ready)
        x = self._states.pop(t_ns)
        self._ref_row[0] = self._refs.pop(t_ns)
        older = [t for t in self._states if t < t_ns]
        self.skipped += len(older)
        for t in older:
            del self._states[t]
        for t in [t for t in self._refs if t < t_ns]:
            del self._refs[t]
        self._last_ns = t_ns
        self._compute(t_ns, x)

    def _compute(self, t_ns: int, x: np.ndarray) -> None:
        ctrl = self.controller
        start = time.perf_counter()
        if all(math.isfinite(v) for v in x):
            y = self.noise.apply(x[None, :], self.rng)
            u = ctrl.update(seconds(t_ns), y, self._ref_row)[0]
            mode = MODE_NOMINAL
        else:
            # A non-finite measurement would poison the integrators: hold the last output.
            u = ctrl.u[0].copy()
            mode = MODE_FALLBACK
            self.get_logger().error(
                f"non-finite state stamped {t_ns} ns: holding the last input",
                throttle_duration_sec=1.0,
            )
        compute_us = (time.perf_counter() - start) * 1e6
        saturated = bool(ctrl.saturated[0])
        seq = self.sequence
        self.sequence += 1
        self.input_pub.publish(pack_input(u, t_ns, seq, self.law, saturated))
        self.status_pub.publish(
            pack_status(
                self.law,
                {k: v[0] for k, v in ctrl.status.items()},
                t_ns,
                seq,
                compute_us,
                saturated,
                mode,
            )
        )


def main(args: list[str] | None = None, law: str = "bstc") -> int:
    """Run controller ``law``; returns the exit code."""
    return main_for(lambda _argv: ControllerNode(law), f"{law}_node", args)


def main_bstc(args: list[str] | None = None) -> int:
    """Entry point ``quad_control bstc_node``."""
    return main(args, "bstc")


def main_bsmc(args: list[str] | None = None) -> int:
    """Entry point ``quad_control bsmc_node``."""
    return main(args, "bsmc")


def main_pid(args: list[str] | None = None) -> int:
    """Entry point ``quad_control pid_node``."""
    return main(args, "pid")
