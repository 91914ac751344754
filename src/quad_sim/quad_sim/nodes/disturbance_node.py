"""disturbance_node: publishes ``disturbance`` (quad_interfaces/Disturbance) on the control
grid, from :class:`quad_sim.core.disturbance.Disturbance` (gust, lumped Delta, seeded
turbulence), driven by the plant's ``state`` (see ``SchedulePublisher``): each step's
disturbance is sampled once, in step order, like the in-process runner's ``sample_many``.
"""

from __future__ import annotations

from collections.abc import Sequence

from quad_common.conversions import pack_disturbance, seconds
from quad_common.node_common import SchedulePublisher, main_for
from quad_common.qos import LOOP_QOS
from quad_common.schema import Field
from quad_interfaces.msg import Disturbance as DisturbanceMsg
from quad_sim.core.disturbance import (
    DISTURBANCE_NODE,
    DISTURBANCE_SCHEMA,
    Disturbance,
    make_disturbance_params,
)


def parameter_schemas() -> dict[str, list[tuple[str, Sequence[Field], bool]]]:
    """Parameters of disturbance_node, for docs/interfaces.md."""
    return SchedulePublisher.schemas(
        DISTURBANCE_NODE, "disturbance (config/scenarios/<case>.yaml)", DISTURBANCE_SCHEMA
    )


class DisturbanceNode(SchedulePublisher):
    """Seeded disturbance samples, one per control step."""

    def __init__(self) -> None:
        super().__init__(DISTURBANCE_NODE)
        self.model = Disturbance(
            self.declare_model("disturbance", DISTURBANCE_SCHEMA, make_disturbance_params)
        )
        self.model.sample(0.0)  # compile/warm up now; reset() restarts the seeded sequence
        self.model.reset()
        self.publisher = self.create_publisher(DisturbanceMsg, "disturbance", LOOP_QOS)
        self.start_schedule(self.par.params["schedule"], self.par.params["graph"])

    def message(self, j: int, t_ns: int) -> bytes:
        return pack_disturbance(self.model.sample(seconds(t_ns)), t_ns, j)


def main(args: list[str] | None = None) -> int:
    """Entry point ``quad_sim disturbance_node``; returns the exit code."""
    return main_for(lambda _argv: DisturbanceNode(), DISTURBANCE_NODE, args)


if __name__ == "__main__":
    raise SystemExit(main())
