# ROS 2 parameter file for damper_node (also read by damper_sim).
#
# Model values are Table 1 of Watanabe & Yoshikawa (2024) as printed; see
# docs/MODEL.md for the readings this project follows and docs/PARAMETERS.md
# for every parameter's unit and allowed range.  Doubles are written with a
# decimal point: an integer here is refused for a double parameter.
# The section key may also be '/**' (any node name).
damper_node:
  ros__parameters:
    # --- model ---
    rho: 0.835  # oil density rho (Table 1 prints 0.835; real damper oil is about 835) [kg/m^3]
    mu: 0.0266  # oil dynamic viscosity mu [Pa s]
    C_d: 0.7  # orifice flow coefficient C_d, (2.1)-(2.2)
    L_m: 0.01  # main-piston thickness L_m (Table 1 L) [m]
    A_m: 0.0016982271788061327  # main-piston area A_m = (0.0465)^2 pi/4 [m^2]
    n_u: 2  # tapered main-piston channels controlled by the upper sub-piston
    n_l: 2  # tapered main-piston channels controlled by the lower sub-piston
    R_u0: 0.00155  # upper channel radius at the piston bottom R_u0 (x~=0) [m]
    R_u1: 0.0023  # upper channel radius at the piston top R_u1 (x~=L_m); > R_u0 [m]
    R_l0: 0.00275  # lower channel radius at the piston bottom R_l0 (x~=0) [m]
    R_l1: 0.002  # lower channel radius at the piston top R_l1 (x~=L_m); < R_l0 [m]
    t_u0: 0.00018  # nominal upper channel gap t_u0, (2.12); <= min(R_u0, R_u1) [m]
    t_l0: 0.00018  # nominal lower channel gap t_l0, (2.12); <= min(R_l0, R_l1) [m]
    C_m_max: 10000000.0  # hydraulic-lock cap on the main-piston viscous coefficient C_m (2.10) when both channels close [N s/m]
    M_u: 0.04  # upper sub-piston mass M_u, (2.7) [kg]
    K_u: 25240.0  # upper spring stiffness K_u, (2.7) [N/m]
    A_u: 0.0016982271788061327  # upper sub-piston area A_u, (2.1) [m^2]
    L_u: 0.001  # upper sub-piston thickness L_u (tube length), (2.1) [m]
    r_u: 0.0001  # upper sub-piston tube radius r_u, (2.1) [m]
    n_s_u: 16  # tube channels in the upper sub-piston (Table 1 n_s), (2.1)
    M_l: 0.04  # lower sub-piston mass M_l, (2.8) [kg]
    K_l: 25240.0  # lower spring stiffness K_l, (2.8) [N/m]
    A_l: 0.0016982271788061327  # lower sub-piston area A_l, (2.1) [m^2]
    L_l: 0.001  # lower sub-piston thickness L_l (tube length), (2.1) [m]
    r_l: 0.0001  # lower sub-piston tube radius r_l, (2.1) [m]
    n_s_l: 16  # tube channels in the lower sub-piston (Table 1 n_s), (2.1)
    # --- initial ---
    u_u0: 0.0  # initial upper sub-piston displacement relative to u_m at the start [m]
    v_u0: 0.0  # initial upper sub-piston velocity [m/s]
    u_l0: 0.0  # initial lower sub-piston displacement relative to u_m at the start [m]
    v_l0: 0.0  # initial lower sub-piston velocity [m/s]
    # --- numerics ---
    dt: 0.0001  # time step of the midpoint scheme (3.4); rounded to whole nanoseconds [s]
    # --- node ---
    publish_rate: 1000.0  # timer rate: the model is advanced and force/energies published once per tick [Hz]
    max_substeps: 100  # cap on model steps per tick; beyond it the tick is an overrun and the rest is carried (the model lags); a lag beyond input_timeout + max_substeps dt is dropped by a translation, or stepped through that many steps a tick where samples hold all of it (the node stalled, not the input) or u_m is held (stale input, up to 2 s)
    input_timeout: 0.1  # input older than this is stale: u_m is held and diagnostics WARN [s]
    input_qos: "reliable"  # QoS of the displacement subscription
    input_depth: 10000  # history depth of the displacement subscription (samples kept while the node is descheduled; only the latest one per tick is used)
    max_displacement: 2.0  # samples with abs(u_m) beyond this are rejected [m]
    max_velocity: 20.0  # samples implying a faster piston than this are rejected and counted (the rig's limit); 0 turns the check off [m/s]
    executor: "events"  # executor used by main(): events (rclpy.experimental.EventsExecutor, driven by a spin_once loop) or single_threaded
    step_on: "timer"  # what advances the model: timer (a tick at publish_rate) or input (every accepted sample steps by its own elapsed time and publishes at once)
    timer_slack: 1.0e-06  # the timer slack of the node's threads (Linux: how late the kernel may end a timed wait, to batch wake-ups; its default, 50 us, delays every tick by up to that): set before the executor starts; 0 keeps the default [s]
    diagnostics_period: 1.0  # period of the /diagnostics status [s]
    energy_every: 1  # publish energy/upper and energy/lower with every Nth force (1: with every one); force is published every tick
    max_force: 0.0  # the rig's force limit: a published force beyond it is clamped to it, counted and reported as ERROR; 0 turns it off (the default, so that it never hides a model defect) [N]
    input_type: "float64"  # the displacement message: float64 (std_msgs/Float64 on displacement) or joint_state (sensor_msgs/JointState on joint_states, as ros2_control's joint_state_broadcaster publishes it: position of joint_name, sampled at header.stamp)
    input_stamp: "auto"  # what times a sample: clock (the publisher's sample clock recovered from the DDS source stamps and sequence numbers), source (the source stamps), header (header.stamp, joint_state only), receipt (the arrival); auto: clock for float64, header for joint_state
    input_rate: 0.0  # the publisher's sample rate for input_stamp clock (0: estimated from the stamps) [Hz]
    joint_name: ""  # the JointState entry that is u_m ('': the message's only entry)
    joint_names: []  # N dampers in one node, one per JointState entry (empty: the single damper of joint_name): each its own model parameters as <joint>.<name> (e.g. fl.K_u) and its own <joint>/force, <joint>/energy/upper, <joint>/energy/lower; effort_topic carries the N efforts in this order
    wrench_topic: ""  # publish geometry_msgs/WrenchStamped here, stamped with the model time of the force, the force on the rod (-F_d) on wrench_axis ('': off)
    wrench_frame: ""  # header.frame_id of the WrenchStamped
    wrench_axis: "z"  # the WrenchStamped force axis that carries -F_d
    strict_parameters: false  # true: a parameter file key or -p override that names no parameter stops the node (exit 1) instead of a warning with the closest name
    effort_topic: ""  # publish std_msgs/Float64MultiArray [-F_d] here, the effort command of a ros2_control forward command controller (e.g. /effort_controller/commands; '': off)
