"""The node log lines the graph benches read (bench/graph_speed.py, dds_timing.py,
startup_cpu.py): the plant's summary (plant_node ``done: ...``) and every node's exit line
(quad_common.node_common ``cpu X s in Y s wall; start-up Z s cpu``). Not a bench itself."""

from __future__ import annotations

import re

#: The nodes of a five-process graph, as scripts/run_case.sh names their logs.
NODES = ("plant", "controller", "reference", "disturbance", "recorder")
#: Steps, simulated s and loop wall s of the plant's summary line.
DONE = re.compile(r"done: (\d+) steps, ([0-9.]+) s simulated in ([0-9.]+) s wall")
#: Its control round trip p50, p99, max, us (later on the same line).
ROUND_TRIP = re.compile(r"round trip p50 (\d+) us, p99 (\d+) us, max (\d+) us")
#: CPU s while spinning, wall s, and the start-up CPU s before it, of a node's exit line.
CPU = re.compile(r"cpu ([0-9.]+) s in ([0-9.]+) s wall(?:; start-up ([0-9.]+) s cpu)?")
