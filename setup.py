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

"""Build script for ff_snap_ros (ament_python)."""

from glob import glob

from setuptools import find_packages, setup

package_name = 'ff_snap_ros'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages',
            ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config',
            glob('config/*.yaml') + glob('config/*.xml')),
        ('share/' + package_name + '/config/paper', glob('config/paper/*.yaml')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='ff_snap_ros maintainers',
    maintainer_email='maintainers@ff-snap-ros.dev',
    description='Sampled-data acceleration and snap feedforward '
                '(multirate ZOH differentiator) for ROS 2 Jazzy.',
    license='Apache-2.0',
    extras_require={'test': ['pytest']},
    entry_points={
        'console_scripts': [
            'trajectory_node = ff_snap_ros.nodes.trajectory_node:main',
            'feedforward_node = ff_snap_ros.nodes.feedforward_node:main',
            'feedback_node = ff_snap_ros.nodes.feedback_node:main',
            'plant_simulator_node = '
            'ff_snap_ros.nodes.plant_simulator_node:main',
            'logger_node = ff_snap_ros.nodes.logger_node:main',
            'demo = ff_snap_ros.apps.demo:demo_main',
            'loop = ff_snap_ros.apps.loop:main',
            'basis_table = ff_snap_ros.apps.demo:basis_table_main',
            'bode_plot = ff_snap_ros.apps.demo:bode_main',
            'tuner = ff_snap_ros.apps.tuner:main',
            'bag_to_npz = ff_snap_ros.recording.convert:main',
        ],
    },
)
