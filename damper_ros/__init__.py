"""damper_ros: the sub-piston oil damper of Watanabe & Yoshikawa (2024) as a ROS 2 force source.

* :mod:`damper_ros.core`: the numerical core and the stream policy, without ROS.
* :mod:`damper_ros.ros`: the rclpy node, the stand-in rig and the DDS participant set-up.
* :mod:`damper_ros.tools`: the ``damper_sim`` and ``damper_demo`` command lines.
"""

__version__ = '0.1.0'
