"""Fixed array layouts shared by the plant, the controllers, the runner and the nodes.

All core kernels are batch-first: arrays have a leading axis N (N quadrotors stepped
together); a single vehicle is N = 1. Frames: world is ENU (z up, REP-103); body is
FLU (x forward, y left, z up). Euler angles are ZYX (yaw psi, pitch theta, roll phi).
"""

# Plant state x[N, STATE_SIZE]
X, Y, Z = 0, 1, 2  # position, world ENU, m
VX, VY, VZ = 3, 4, 5  # velocity, world ENU, m/s
PHI, THETA, PSI = 6, 7, 8  # Euler angles roll, pitch, yaw, rad
P, Q, R = 9, 10, 11  # body rates about body x, y, z, rad/s
W1, W2, W3, W4 = 12, 13, 14, 15  # rotor speeds, rad/s (signed sqrt of w^2 in ideal mode)
STATE_SIZE = 16

# Control input u[N, INPUT_SIZE]: paper's U1..U4
U1, U2, U3, U4 = 0, 1, 2, 3  # thrust N (body z), roll/pitch/yaw torque N*m (body x, y, z)
INPUT_SIZE = 4

# Disturbance d[N, DIST_SIZE], held over one exchange period (zero-order hold)
DZ, DPHI, DTHETA, DPSI = 0, 1, 2, 3  # lumped Delta: m/s^2 on z, rad/s^2 on p, q, r
WIND_X, WIND_Y, WIND_Z = 4, 5, 6  # wind (air) velocity, world ENU, m/s
DIST_SIZE = 7

# Reference ref[N, REF_SIZE]: channel-major (z, phi, theta, psi) x (value, d/dt, d2/dt2)
CH_Z, CH_PHI, CH_THETA, CH_PSI = 0, 1, 2, 3  # channel index, also into tracking arrays
REF_SIZE = 12
#: Names of the ref columns in layout order (AttitudeAltitudeReference fields).
REFERENCE_FIELDS = tuple(
    f"{ch}{suffix}" for ch in ("z", "phi", "theta", "psi") for suffix in ("", "_dot", "_ddot")
)

# Controller status: per vehicle one [4] array (channel order) for each name, in
# ControllerStatus message order.
STATUS_FIELDS = (
    "tracking_error",
    "velocity_error",
    "sliding_surface",
    "surface_integral",
    "sta_state",
)


def ref_index(channel: int, derivative: int) -> int:
    """Column of ``ref`` holding ``derivative`` (0, 1, 2) of ``channel`` (CH_*)."""
    return 3 * channel + derivative
