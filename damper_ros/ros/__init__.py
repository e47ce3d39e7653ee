"""The ROS 2 side: the damper node, the stand-in rig and the DDS participant set-up."""
