# ROS 2 parameter file for damper_node: a car's four dampers in one node.
#
# One sensor_msgs/JointState on joint_states carries the four joints (as ros2_control's
# joint_state_broadcaster publishes them); each joint is a damper with its own model
# parameters (<joint>.<name>; the values not given are the shared ones below, Table 1 by
# default) and its own <joint>/force, <joint>/energy/upper, <joint>/energy/lower.  The four
# efforts go out in one std_msgs/Float64MultiArray, in joint_names order, for a
# forward_command_controller of the four joints.  Doubles are written with a decimal point.
damper_node:
  ros__parameters:
    input_type: joint_state
    joint_names: [front_left, front_right, rear_left, rear_right]
    effort_topic: /effort_controller/commands
    # the rear axle: stiffer sub-piston springs
    rear_left:
      K_u: 40000.0
      K_l: 40000.0
    rear_right:
      K_u: 40000.0
      K_l: 40000.0
