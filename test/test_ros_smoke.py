# Copyright 2026 ff_snap_ros maintainers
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

"""Smoke test of the installation: rclpy, Fast DDS, the ament index."""

import os

import pytest
from rosutil import Probe, spin

pytestmark = pytest.mark.ros

EXECUTABLES = ('trajectory_node', 'feedforward_node', 'feedback_node',
               'plant_simulator_node', 'logger_node', 'demo')


def test_rclpy_is_jazzy_on_fast_dds():
    import rclpy
    from rclpy.utilities import get_rmw_implementation_identifier
    expected = os.environ.get('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')
    assert get_rmw_implementation_identifier() == expected
    from importlib.metadata import PackageNotFoundError, version
    try:
        wheel = version('ros-rclpy')
    except PackageNotFoundError:
        wheel = None
    if wheel is None:                       # apt ROS on a robot
        assert os.environ.get('ROS_DISTRO') == 'jazzy'
    else:                                   # the pinned wheels
        assert wheel == '7.1.6', 'rclpy %s is not Jazzy' % wheel
    assert rclpy is not None


def test_publish_subscribe_round_trip(ros, executor):
    from std_msgs.msg import String
    ctx, _ = ros
    a, b = Probe(ctx, 'a'), Probe(ctx, 'b')
    executor.add_node(a)
    executor.add_node(b)
    got = b.listen(String, 'chatter')
    pub = a.publisher(String, 'chatter')
    spin(executor, lambda: a.matched('/chatter', subscribers=1))
    pub.publish(String(data='hello over Fast DDS'))
    spin(executor, lambda: got)
    assert got[0].data == 'hello over Fast DDS'


def test_ament_index_resolves_the_package():
    from ament_index_python.packages import get_package_prefix
    prefix = get_package_prefix('ff_snap_ros')
    lib = os.path.join(prefix, 'lib', 'ff_snap_ros')
    assert os.path.isdir(lib)
    for exe in EXECUTABLES:
        assert os.access(os.path.join(lib, exe), os.X_OK), exe
    share = os.path.join(prefix, 'share', 'ff_snap_ros', 'package.xml')
    assert os.path.isfile(share)
