#!/bin/bash
# Source ROS 2 and the mtd workspace, then become the command (exec, so it
# receives the signals `docker stop` / Ctrl-C send).
set -e
source "/opt/ros/${ROS_DISTRO:-jazzy}/setup.bash"
source /ws/install/setup.bash
exec "$@"
