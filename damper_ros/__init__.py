# Copyright 2026 damper_ros maintainers
#
# Licensed under the Apache License, Version 2.0 (the "License");
# you may not use this file except in compliance with the License.
# You may obtain a copy of the License at
#
#     http://www.apache.org/licenses/LICENSE-2.0
#
# Unless required by applicable law or agreed to in writing, software
# distributed under the License is distributed on an "AS IS" BASIS,
# WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
# See the License for the specific language governing permissions and
# limitations under the License.


"""
damper_ros: the sub-piston oil damper of Watanabe & Yoshikawa (2024) as a ROS 2 force source.

* :mod:`damper_ros.core`: the numerical core and the stream policy, without ROS.
* :mod:`damper_ros.ros`: the rclpy node, the stand-in rig and the DDS participant set-up.
* :mod:`damper_ros.tools`: the ``damper_sim`` and ``damper_demo`` command lines.
"""

__version__ = '0.1.0'
