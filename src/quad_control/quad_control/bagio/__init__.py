"""rosbag2 recording and reading of quadrotor runs with ``rosbags`` only (no rclpy).

Laid out like rosbags' own package:

- :mod:`.record`: :class:`BagRecorder`, the writer of the recorder node: one file per
  run in small chunks (a SIGKILL loses at most the open chunk, ``chunk_seconds``), split
  only when asked;
- :mod:`.recover`: :func:`recover` closes the open file of a killed recording and rebuilds
  ``metadata.yaml`` (``python -m quad_control.bagio recover BAG``);
- :mod:`.mcap_repair`: closing an MCAP file left without summary and footer, in place;
- :mod:`.export`: :func:`write_sim_result`, an in-process run as the graph's bag;
- :mod:`.read`: :func:`read_run`, topics found by type and name, aligned on the state's
  stamps, with loss accounting;
- :mod:`.batch`: a topic's messages straight from the MCAP chunk indexes, decoded with numpy;
- :mod:`.cli`: ``recover`` and ``info``;
- :mod:`.storage`: the only override of rosbags internals (pinned to one rosbags release);
- :mod:`.metadata`, :mod:`.common`: metadata.yaml, the error, types and topic roles.

Messages are encoded and decoded by the codec generated from the ``.msg`` files
(:mod:`quad_common.codec`; the graph's pack functions: :mod:`quad_common.raw`).

Topics (relative names, inside a namespace ``ns``: ``/ns/state`` ...) and their roles:

=================== ======================================== ==============================
role                type                                     content
=================== ======================================== ==============================
state               quad_interfaces/msg/QuadState            plant state x(t_k)
reference           quad_interfaces/msg/AttitudeAltitudeReference  z, phi, theta, psi refs
control_input       quad_interfaces/msg/ControlInput         U1..U4 applied at t_k
controller_status   quad_interfaces/msg/ControllerStatus     controller internals
disturbance         quad_interfaces/msg/Disturbance          lumped Delta + wind
plant_status        quad_interfaces/msg/PlantStatus          plant health counters (optional)
odom, /clock        nav_msgs/msg/Odometry, rosgraph_msgs/msg/Clock (recorded, not analysed)
=================== ======================================== ==============================
"""

from quad_common.codec import PLANT_COUNTERS, codec, msg_dirs, typestore
from quad_common.layout import STATUS_FIELDS
from quad_control.bagio.cli import main
from quad_control.bagio.common import (
    CLOCK_T,
    CONTROL_T,
    DISTURBANCE_BLOCK_T,
    DISTURBANCE_T,
    ODOM_T,
    PKG_MSG,
    PLANT_STATUS_T,
    PLANT_STATUS_TOPIC,
    REFERENCE_BLOCK_T,
    REFERENCE_T,
    REQUIRED_ROLES,
    ROLES,
    STATE_T,
    STATUS_T,
    STORAGES,
    BagError,
)
from quad_control.bagio.export import write_sim_result
from quad_control.bagio.read import (
    MAX_LISTED_MISSING,
    RunData,
    TopicLoss,
    decimation,
    loss_from_sequences,
    open_reader,
    plant_health,
    read_run,
)
from quad_control.bagio.record import BagRecorder
from quad_control.bagio.recover import RecoverReport, recover

__all__ = [
    "CLOCK_T",
    "CONTROL_T",
    "DISTURBANCE_BLOCK_T",
    "DISTURBANCE_T",
    "MAX_LISTED_MISSING",
    "ODOM_T",
    "PKG_MSG",
    "PLANT_COUNTERS",
    "PLANT_STATUS_T",
    "PLANT_STATUS_TOPIC",
    "REFERENCE_BLOCK_T",
    "REFERENCE_T",
    "REQUIRED_ROLES",
    "ROLES",
    "STATE_T",
    "STATUS_FIELDS",
    "STATUS_T",
    "STORAGES",
    "BagError",
    "BagRecorder",
    "RecoverReport",
    "RunData",
    "TopicLoss",
    "codec",
    "decimation",
    "loss_from_sequences",
    "main",
    "msg_dirs",
    "open_reader",
    "plant_health",
    "read_run",
    "recover",
    "typestore",
    "write_sim_result",
]
