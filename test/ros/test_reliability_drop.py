"""Message-loss sweep in real time (issue 6, item 3): 0 / 5 / 10 / 20 % drop per controller.

Each run: recorder, reference, disturbance, controller and plant as processes, plant in
real-time mode (wall timer at 1 kHz), case 2 (gust at 8 s, lumped Delta) on the
``physical`` plant profile (air drag and rotors limited to thrust-to-weight 2: the paper's
ideal actuators ask for thousands of N at the climb start, which no real loop with latency
survives, and without drag nothing damps the rotor-limited climb), 10 s, and the
controller's ``fault.drop_probability`` set to the level under test (both inputs; seeded)
and its real-time watchdog on (as run_case.sh --mode realtime sets it).
From the bag: the altitude IAE over the run and the RMS altitude error over 2-10 s, the max
|roll/pitch tracking error| over 2-10 s, and the plant's stale-input count (its summary
line) and late steps (periods the plant integrated without publishing a state: the
machine's own real-time misses). "Stable" = every recorded state finite, max |roll|,
|pitch| < 0.5 rad (the references stay below 0.2 rad) and |z - z_d| < 1 m at the end. The
table is printed. Asserted:

- every run completes and records states;
- the drops happened as requested: the controller's exit line ``dropped by fault injection
  D of N`` has N >= 1000 offered messages (~2 per ms over 10 s), D within 5 standard
  deviations of the binomial mean N p (two-sided tail ~6e-7 per level), D = 0 at 0 %;
- BSTC and PID are stable at every level up to 10 % (both have 10-20 ms of delay margin,
  docs/robustness.md; BSMC with its 1 ms margin, and 20 % loss, are measured, not asserted)
  in every run where the machine kept the 1 kHz loop: at most LATE_LIMIT (10 %) of the plant's
  ticks late. A run past that measures the machine, not the message loss (two test suites
  sharing the 2 cores left 1951 of 10 000 ticks late and PID unstable at 0 % loss); its row says
  "not judged" with the late count. The loss itself is asserted stable, load-independently,
  in lockstep: test/core/test_message_loss.py and test/ros/test_message_loss_lockstep.py.

The four loop nodes run at real-time priority where the test may set it (root or
CAP_SYS_NICE: ``ros_testing.realtime_prefix``; CI runs as root). Without it a loaded
machine deschedules the 1 kHz loop for long stretches (measured while other test runs
shared the 2 cores: 1300-7900 of 10 000 ticks late and BSTC/PID unstable at 0 % loss in 3
of 6 runs); with it the same load left 20-450 ticks late and every run stable.
"""

from __future__ import annotations

import re
import signal

import pytest
import yaml
from loss_testing import DROP_SIGMAS, STABLE_LAWS, STABLE_UP_TO, drop_count_ok, loss_figures
from ros_testing import REPO_ROOT, realtime_prefix, wait_until

pytestmark = [pytest.mark.ros, pytest.mark.slow]

ROS2RUN = str(REPO_ROOT / "scripts" / "ros2run")
CASE, DURATION = "case2_gust", 10.0
LEVELS = (0.0, 0.05, 0.1, 0.2)
LAWS = ("bstc", "bsmc", "pid")
PROFILE = "physical"
ACK_TIMEOUT_S = 30.0  # the nodes' graph.ack_timeout default
LATE_LIMIT = 0.10  # share of late plant ticks up to which a run's stability is judged


def one_run(processes, ros_env, tmp_path, law, drop):
    from quad_control.bagio import read_run
    from quad_control.core.scenario import node_param_files

    tag = f"{law}_{int(drop * 100)}"
    bag = tmp_path / tag
    run = tmp_path / f"{tag}.yaml"
    run.write_text(
        yaml.safe_dump(
            {
                "plant_node": {
                    "ros__parameters": {
                        "mode": "realtime",
                        "duration": DURATION,
                        "lockstep": {"state_subscribers": 4},
                    }
                },
                "recorder_node": {"ros__parameters": {"output": str(bag)}},
                f"{law}_node": {
                    "ros__parameters": {
                        "fault": {"drop_probability": drop, "seed": 7},
                        "safety": {"watchdog": True},
                    }
                },
            }
        )
    )

    def start(pkg, exe, node):
        files = (
            node_param_files(CASE, law, node, profile=PROFILE) if node != "recorder_node" else []
        )
        # The loop's four nodes at real-time priority (where allowed): the sweep measures
        # message loss, not the machine's other load; the recorder is outside the loop.
        prio = realtime_prefix() if node != "recorder_node" else []
        args = [*prio, ROS2RUN, pkg, exe, "--ros-args"]
        for f in [*files, run]:
            args += ["--params-file", str(f)]
        return processes.start(args, env=ros_env, name=f"{exe}:{tag}")

    recorder = start("quad_control", "recorder_node", "recorder_node")
    others = [
        start("quad_control", "reference_node", "reference_node"),
        start("quad_sim", "disturbance_node", "disturbance_node"),
        start("quad_control", f"{law}_node", "controller"),
    ]
    plant = start("quad_sim", "plant_node", "plant_node")
    assert plant.wait(DURATION + 120.0) == 0, plant.describe()
    # Stopped as run_case.sh stops them: SIGINT to all at once; each then waits up to its
    # graph.ack_timeout (30 s) for the niced recorder to acknowledge its last messages, which
    # on a loaded machine takes more than the 10 s a plain stop allows.
    for p in others:
        p.signal(signal.SIGINT)
    for p in others:
        assert p.reap(ACK_TIMEOUT_S + 10.0) == 0, p.describe()
    controller = others[-1]
    fault = re.search(r"dropped by fault injection (\d+) of (\d+)", controller.stderr_text)
    assert fault, f"no fault-injection summary; {controller.describe()}"
    recorder.signal(signal.SIGINT)
    assert recorder.reap(30.0) == 0, recorder.describe()
    wait_until(lambda: (bag / "metadata.yaml").exists(), 10.0, "the bag")
    data = read_run(bag)
    log = plant.stderr_text + "\n".join(plant.stdout_lines)
    m = re.search(r"stale inputs (\d+)", log)
    late = re.search(r"late steps (\d+)", log)
    return {
        # Real-time stamps are ROS times (epoch + k * period): scenario time from the epoch.
        **loss_figures(data.t - data.t[0], data.x, data.ref, DURATION),
        "stale": int(m.group(1)) if m else -1,
        "late": int(late.group(1)) if late else -1,
        "states": data.t.size,
        "dropped": int(fault.group(1)),
        "offered": int(fault.group(2)),
    }


def judged(r: dict) -> bool:
    """The machine kept real time well enough for the run's stability to say something."""
    return 0 <= r["late"] <= LATE_LIMIT * DURATION * 1000


def test_drop_sweep_in_real_time(processes, ros_env, tmp_path):
    rows = []
    for law in LAWS:
        for drop in LEVELS:
            r = one_run(processes, ros_env, tmp_path, law, drop)
            rows.append((law, drop, r))
            processes.stop_all()
            processes.processes.clear()
    lines = [
        "| controller | drop | dropped / offered | IAE z (m s) | RMS e_z 2-10 s (m) | "
        "max abs e_att (rad) | plant late steps | plant stale inputs | stable |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for law, drop, r in rows:
        lines.append(
            f"| {law} | {drop * 100:.0f} % | {r['dropped']} / {r['offered']} | "
            f"{r['iae_z']:.3f} | {r['rms_z']:.4f} | "
            f"{r['max_att']:.4f} | {r['late']} | {r['stale']} | "
            f"{('yes' if r['stable'] else 'NO') if judged(r) else 'not judged'} |"
        )
    table = "\n".join(lines)
    print("\n" + table)
    for law, drop, r in rows:
        assert r["states"] > 0, (law, drop, r)
        assert drop_count_ok(r["dropped"], r["offered"], drop), (
            f"{law} at {drop:.0%}: dropped {r['dropped']} of {r['offered']}, expected "
            f"{drop * r['offered']:.0f} +- {DROP_SIGMAS:g} sigma\n{table}"
        )
        if law in STABLE_LAWS and drop <= STABLE_UP_TO and judged(r):
            assert r["stable"], f"{law} unstable at {drop:.0%} loss\n{table}"
    unjudged = [f"{law} {drop:.0%} ({r['late']} late)" for law, drop, r in rows if not judged(r)]
    if unjudged:
        print(f"not judged, the machine missed > {LATE_LIMIT:.0%} of the ticks: {unjudged}")
