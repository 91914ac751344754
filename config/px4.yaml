# PX4-style cascade (not one of the paper's laws; docs/laws.md): PX4's multicopter defaults
# per channel as (p, rate_p, rate_i, rate_d, rate_max, int_lim):
#   z:     MPC_Z_P 1.0, MPC_Z_VEL_P_ACC 4.0, MPC_Z_VEL_I_ACC 2.0, MPC_Z_VEL_D_ACC 0.0,
#          MPC_Z_VEL_MAX_UP 3.0 m/s, integrator limit one g (PX4's);
#   phi:   MC_ROLL_P 6.5, MC_ROLLRATE_P/I/D 0.15/0.2/0.003, MC_ROLLRATE_MAX 220 deg/s,
#          MC_RR_INT_LIM 0.3;  theta: the MC_PITCH* twins (same values);
#   psi:   MC_YAW_P 2.8, MC_YAWRATE_P/I/D 0.2/0.1/0.0, MC_YAWRATE_MAX 200 deg/s, MC_YR_INT_LIM 0.3.
# Rate gains and integrator limits (PX4: normalised torque) times A = tau_max / I of
# config/vehicle.yaml: A_phi = A_theta = l T_max / (4 Ixx) = 97.773 rad/s^2,
# A_psi = 2 C_D T_max / (4 C_T Izz) = 11.753 rad/s^2 (T_max = thrust_to_weight m g); rates in rad/s.
# Values: quad_control.core.controllers.px4.px4_gains(config/vehicle.yaml) (test_controller_px4.py).
px4_node:
  ros__parameters:
    z:
      p: 1.0
      rate_p: 4.0
      rate_i: 2.0
      rate_d: 0.0
      rate_max: 3.0
      int_lim: 9.81
    phi:
      p: 6.5
      rate_p: 14.665950000000002
      rate_i: 19.554600000000008
      rate_d: 0.2933190000000001
      rate_max: 3.839724354387525
      int_lim: 29.331900000000005
    theta:
      p: 6.5
      rate_p: 14.665950000000002
      rate_i: 19.554600000000008
      rate_d: 0.2933190000000001
      rate_max: 3.839724354387525
      int_lim: 29.331900000000005
    psi:
      p: 2.8
      rate_p: 2.3506389776357834
      rate_i: 1.1753194888178917
      rate_d: 0.0
      rate_max: 3.490658503988659
      int_lim: 3.5259584664536745
    control_period: 0.001
    anti_windup: true
    tilt_limit: 1.0
