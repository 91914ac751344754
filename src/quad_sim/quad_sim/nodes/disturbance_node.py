"""disturbance_node: publishes ``disturbance_block`` (quad_interfaces/DisturbanceBlock, one per
``lookahead`` steps; the default) or, with ``output: sample``,
``disturbance`` (quad_interfaces/Disturbance, one per step) on the control grid, from
:class:`quad_sim.core.disturbance.Disturbance` built from the component groups its parameters
list (``gust.*``, ``lumped.*``, ``turbulence.*``, ``wind_shear.*``, ...; none: zero).

A function of time only is published ahead of the plant (``SchedulePublisher``): each step's
disturbance is sampled once, in step order, like the in-process runner's ``sample_many``.
With a component that reads the vehicle's state (``uses_state``, e.g. ``wind_shear``) the
node instead answers every ``state(t_k)`` of its run with d(t_k, x_k), as the runner samples
step by step (in lockstep the plant waits for that answer; in real time it holds the last one);
in block output each answer is a block of one sample.
"""

from __future__ import annotations

from collections.abc import Sequence

from quad_common.conversions import (
    pack_disturbance,
    pack_disturbance_block,
    seconds,
    unpack_state,
)
from quad_common.layout import STATE_SIZE
from quad_common.node_common import main_for
from quad_common.schedule import SchedulePublisher
from quad_common.schema import Field
from quad_interfaces.msg import Disturbance as DisturbanceMsg
from quad_interfaces.msg import DisturbanceBlock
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
    """Seeded disturbance samples, one per control step (in blocks by default)."""

    pack_sample = staticmethod(pack_disturbance)
    pack_block = staticmethod(pack_disturbance_block)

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
        self.create_output("disturbance", DisturbanceMsg, DisturbanceBlock)
        self._last_k = -1  # newest step answered (state-reading components)
        self.start_schedule(
            self.par.params["schedule"],
            self.par.params["graph"],
            on_state=self._on_state if self.model.uses_state else None,
        )

    def _on_state(self, raw: bytes) -> None:
        """State-reading components: d(t_k, x_k) for this run's state(t_k), once per step,
        in step order."""
        if not self.admit("state", "state", raw):
            return
        t_ns, x = unpack_state(raw)
        k = self.step_of(t_ns)
        if k is None or k <= self._last_k:  # off the grid, or a repeat (or older): answered
            return
        self._last_k = k
        self.publish_samples(k, [self.model.sample(seconds(k * self.period_ns), x)])


def main(args: list[str] | None = None) -> int:
    """Entry point ``quad_sim disturbance_node``: runs the node, then ends
    the process with its exit code (main_for)."""
    return main_for(lambda _argv: DisturbanceNode(), DISTURBANCE_NODE, args)


if __name__ == "__main__":
    raise SystemExit(main())
