"""reference_node: publishes the configured scenario's reference
(:class:`quad_control.core.reference.Reference`) on the control grid, driven by the plant's
``state`` and published ``lookahead`` steps ahead (``SchedulePublisher``) so the controller
holds reference(t_k) before state(t_k) arrives: ``reference_block``
(quad_interfaces/AttitudeAltitudeReferenceBlock, one per ``lookahead`` steps; the default) or,
with ``output: sample``, ``reference`` (AttitudeAltitudeReference, one per step).
"""

from __future__ import annotations

from collections.abc import Sequence

from quad_common.conversions import pack_reference, pack_reference_block
from quad_common.node_common import main_for
from quad_common.schedule import SchedulePublisher
from quad_common.schema import Field
from quad_control.core.reference import (
    NODE_NAME,
    REFERENCE_SCHEMA,
    Reference,
    make_reference_params,
)
from quad_interfaces.msg import AttitudeAltitudeReference, AttitudeAltitudeReferenceBlock


def parameter_schemas() -> dict[str, list[tuple[str, Sequence[Field], bool]]]:
    """Parameters of reference_node, for docs/interfaces.md."""
    return SchedulePublisher.schemas(
        NODE_NAME, "reference (config/scenarios/<case>.yaml)", REFERENCE_SCHEMA
    )


class ReferenceNode(SchedulePublisher):
    """Scenario reference, one sample per control step (in blocks by default)."""

    pack_sample = staticmethod(pack_reference)
    pack_block = staticmethod(pack_reference_block)

    def __init__(self) -> None:
        super().__init__(NODE_NAME)
        self.model = Reference(
            self.declare_model("reference", REFERENCE_SCHEMA, make_reference_params)
        )
        self.model.sample(0.0)  # compile the numba kernel before the run starts
        self.create_output("reference", AttitudeAltitudeReference, AttitudeAltitudeReferenceBlock)
        self.start_schedule(self.par.params["schedule"], self.par.params["graph"])


def main(args: list[str] | None = None) -> int:
    """Entry point ``quad_control reference_node``: runs the node, then ends
    the process with its exit code (main_for)."""
    return main_for(lambda _argv: ReferenceNode(), NODE_NAME, args)


if __name__ == "__main__":
    raise SystemExit(main())
