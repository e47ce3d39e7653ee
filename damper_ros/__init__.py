"""damper_ros: the sub-piston oil damper of Watanabe & Yoshikawa (2024) as a ROS 2 force source.

The numerical core (:mod:`damper_ros.params`, :mod:`damper_ros.model`,
:mod:`damper_ros.simulate`) imports no ROS; :mod:`damper_ros.node` is the rclpy adapter.
"""

__version__ = "0.1.0"
