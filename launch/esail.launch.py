"""The E-sail service with launch_ros: ``ros2 launch esail_ros esail.launch.py case:=E``.

The recorder, the controller and the simulator of `esail launch`, with one parameter
file: ``params_file:=PATH`` (default: the installed ``config/case_<case>.yaml``). The
simulator waits for its subscribers, so the recording starts at t = 0. Unlike
`esail launch`, the ROS domain and discovery range are the environment's.
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare


def generate_launch_description() -> LaunchDescription:
    params_file = LaunchConfiguration("params_file")
    return LaunchDescription([
        DeclareLaunchArgument("case", default_value="E", description="case letter A..J"),
        DeclareLaunchArgument(
            "params_file",
            default_value=[FindPackageShare("esail_ros"), "/config/case_",
                           LaunchConfiguration("case"), ".yaml"],
            description="ROS parameter file of the case (model under /**, node sections)"),
        Node(package="esail_ros", executable="esail-recorder", name="esail_recorder",
             parameters=[params_file], output="screen"),
        Node(package="esail_ros", executable="esail-controller", name="esail_controller",
             parameters=[params_file], output="screen"),
        Node(package="esail_ros", executable="esail-simulator", name="esail_simulator",
             parameters=[params_file, {"wait_for_subscribers": True}], output="screen"),
    ])
