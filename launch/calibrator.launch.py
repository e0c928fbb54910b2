"""Launch the sesc_ros calibrator with a preset config (ddad6 or stereo).

    ros2 launch sesc_ros calibrator.launch.py preset:=ddad6 use_sim_time:=true
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration, PythonExpression
from launch_ros.actions import Node

from launch import LaunchDescription


def generate_launch_description():
    share = get_package_share_directory('sesc_ros')
    preset = LaunchConfiguration('preset')
    params = PythonExpression(["'", os.path.join(share, 'config', ''), "' + '", preset, "' + '.yaml'"])
    return LaunchDescription([
        DeclareLaunchArgument('preset', default_value='ddad6', description='config/<preset>.yaml'),
        DeclareLaunchArgument('use_sim_time', default_value='false',
                              description='true when playing a bag with --clock'),
        Node(package='sesc_ros', executable='calibrator', name='calibrator', output='screen',
             parameters=[params, {'use_sim_time': LaunchConfiguration('use_sim_time')}]),
    ])
