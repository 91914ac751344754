"""disturbance_node: publishes ``disturbance`` (quad_interfaces/Disturbance) on the control
grid, from :class:`quad_sim.core.disturbance.Disturbance` built from the component groups its
parameters list (``gust.*``, ``lumped.*``, ``turbulence.*``, ``wind_shear.*``, ...; none: zero).

A function of time only is published ahead of the plant (``SchedulePublisher``): each step's
disturbance is sampled once, in step order, like the in-process runner's ``sample_many``.
With a component that reads the vehicle's state (``uses_state``, e.g. ``wind_shear``) the
node instead answers every ``state(t_k)`` of its run with d(t_k, x_k), as the runner samples
step by step (in lockstep the plant waits for that answer; in real time it holds the last one).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import rclpy

from quad_common.conversions import pack_disturbance, seconds, unpack_state, with_run_tag
from quad_common.layout import STATE_SIZE
from quad_common.node_common import SchedulePublisher, main_for
from quad_common.qos import LOOP_QOS
from quad_common.schema import Field
from quad_interfaces.msg import Disturbance as DisturbanceMsg
from quad_interfaces.msg import QuadState
from quad_sim.core.disturbance import (
    COMPONENTS,
    DISTURBANCE_NODE,
    Disturbance,
    component_groups,
    make_disturbance_params,
)


def parameter_schemas() -> dict[str, list[tuple[str, Sequence[Field], bool]]]:
    """Parameters of disturbance_node, for docs/interfaces.md: one optional group per
    registered component, then schedule and graph."""
    groups = [
        (f"component `{name}` (optional group of config/scenarios/<case>.yaml)", cls.schema)
        for name, cls in COMPONENTS.items()
    ]
    table = SchedulePublisher.schemas(DISTURBANCE_NODE, *groups[0])
    table[DISTURBANCE_NODE][1:1] = [(label, schema, False) for label, schema in groups[1:]]
    return table


class DisturbanceNode(SchedulePublisher):
    """Seeded disturbance samples, one per control step."""

    def __init__(self) -> None:
        super().__init__(DISTURBANCE_NODE)
        # The groups given (params files, -p) are the components used; only those are
        # declared, so a key of an unknown group is refused like any unknown parameter.
        used = component_groups(getattr(self, "_parameter_overrides", {}))
        schema = tuple(f for name in used for f in COMPONENTS[name].schema)
        self.model = Disturbance(
            self.declare_model(
                "disturbance", schema, lambda v: make_disturbance_params(v, enable=used)
            )
        )
        state = None if not self.model.uses_state else [0.0] * STATE_SIZE
        self.model.sample(0.0, state)  # compile/warm up now; reset() restarts the sequences
        self.model.reset()
        self.publisher = self.create_publisher(DisturbanceMsg, "disturbance", LOOP_QOS)
        if self.model.uses_state:
            self._answer_states(self.par.params["schedule"], self.par.params["graph"])
        else:
            self.start_schedule(self.par.params["schedule"], self.par.params["graph"])

    def message(self, j: int, t_ns: int) -> bytes:
        return pack_disturbance(self.model.sample(seconds(t_ns)), t_ns, j)

    # -- state-reading components: one answer per state ---------------------------------
    def _answer_states(self, schedule: dict[str, Any], graph: dict[str, Any]) -> None:
        """Once ``disturbance`` has a subscriber, take ``state`` on the probe node (the
        plant's start-up gate waits for ``<name>_state_probe``), spun by this node's
        executor, and answer each state in the callback."""
        self.period_ns = round(schedule["control_period"] * 1e9)
        self.next_j = 0  # answers published (logged at exit)
        self._last_k = -1
        self._probe = None  # SchedulePublisher.poll: nothing to poll
        self._probe_node = None
        self.flush_on_exit(self.publisher)

        def subscribe() -> None:
            self._probe_node = rclpy.create_node(
                f"{self.get_name()}_state_probe",
                namespace=self.get_namespace(),
                context=self.context,
                start_parameter_services=False,
                use_global_arguments=False,
            )
            self._probe_node.create_subscription(
                QuadState,
                self.resolve_topic_name("state"),
                self._timed(self._on_state),
                LOOP_QOS,
                raw=True,
            )
            self.executor.add_node(self._probe_node)
            self.get_logger().info(f"{self.publisher.topic_name} matched; answering state")

        self.when_connected(
            [
                (
                    f"topic '{self.publisher.topic_name}': no subscriber matched",
                    lambda: self.run_subscriptions(self.publisher, 1),
                )
            ],
            timeout=graph["graph.match_timeout"],
            settle=graph["graph.settle_time"],
            on_ready=subscribe,
        )

    def _on_state(self, raw: bytes) -> None:
        """d(t_k, x_k) for this run's state(t_k), once per step, in step order."""
        if not self.admit("state", "state", raw):
            return
        t_ns, x = unpack_state(raw)
        k, off = divmod(t_ns, self.period_ns)
        if off:
            self.error_every(
                f"state stamped {t_ns} ns is off this node's grid of {self.period_ns} ns: "
                "control_period differs from the plant's",
                key="state grid",
            )
            return
        if k <= self._last_k:  # a repeat (or older): answered already
            return
        self._last_k = k
        d = self.model.sample(seconds(t_ns), x)
        self.publisher.publish(with_run_tag(pack_disturbance(d, t_ns, k), self.run_tag))
        self.next_j += 1

    def destroy_node(self) -> None:
        probe = getattr(self, "_probe_node", None)
        if probe is not None and self.model.uses_state and self.executor is not None:
            self.executor.remove_node(probe)
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    """Entry point ``quad_sim disturbance_node``; returns the exit code."""
    return main_for(lambda _argv: DisturbanceNode(), DISTURBANCE_NODE, args)


if __name__ == "__main__":
    raise SystemExit(main())
