"""Another checkout's sources on a benchmark's path, for the runs of a paired comparison (`--before TREE`).

    git worktree add --detach ../before REV
    (cd ../before/ros2_ws && AMENT_PREFIX_PATH=$PWD/../../main/.venv ../../main/.venv/bin/colcon build --symlink-install)

A launch of that tree needs its own colcon build (its nodes run from its ros2_ws/install); an in-process
run needs only its src/mtd_core (benchmarks/paired_engine_speed.py).
"""

PACKAGES = ('mtd_core', 'mtd_interfaces', 'mtd_bringup', 'mtd_world', 'mtd_sensor_agent', 'mtd_evaluator')
