"""reference_node: publishes ``reference`` (quad_interfaces/AttitudeAltitudeReference) for the
configured scenario (:class:`quad_control.core.reference.Reference`) on the control grid,
driven by the plant's ``state`` and published ``lookahead`` steps ahead (``SchedulePublisher``)
so the controller holds reference(t_k) before state(t_k) arrives.
"""

from __future__ import annotations

from collections.abc import Sequence

from quad_common.conversions import pack_reference, seconds
from quad_common.node_common import main_for
from quad_common.qos import LOOP_QOS
from quad_common.schedule import SchedulePublisher
from quad_common.schema import Field
from quad_control.core.reference import (
    NODE_NAME,
    REFERENCE_SCHEMA,
    Reference,
    make_reference_params,
)
from quad_interfaces.msg import AttitudeAltitudeReference


def parameter_schemas() -> dict[str, list[tuple[str, Sequence[Field], bool]]]:
    """Parameters of reference_node, for docs/interfaces.md."""
    return SchedulePublisher.schemas(
        NODE_NAME, "reference (config/scenarios/<case>.yaml)", REFERENCE_SCHEMA
    )


class ReferenceNode(SchedulePublisher):
    """Scenario reference, one message per control step."""

    def __init__(self) -> None:
        super().__init__(NODE_NAME)
        self.model = Reference(
            self.declare_model("reference", REFERENCE_SCHEMA, make_reference_params)
        )
        self.model.sample(0.0)  # compile the numba kernel before the run starts
        self.publisher = self.create_publisher(AttitudeAltitudeReference, "reference", LOOP_QOS)
        self.start_schedule(self.par.params["schedule"], self.par.params["graph"])

    def message(self, j: int, t_ns: int, stamp_ns: int) -> bytes:
        return pack_reference(self.model.sample(seconds(t_ns)), stamp_ns, j)


def main(args: list[str] | None = None) -> int:
    """Entry point ``quad_control reference_node``; returns the exit code."""
    return main_for(lambda _argv: ReferenceNode(), NODE_NAME, args)


if __name__ == "__main__":
    raise SystemExit(main())
