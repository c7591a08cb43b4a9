# syntax=docker/dockerfile:1
#
# The mtd nodes on ROS 2 Jazzy (ros:jazzy is the ros-base image, Ubuntu 24.04).
# The build context is the repository root:
#
#   docker build -f docker/Dockerfile -t mtd .
#
# /ws is a colcon workspace: /ws/src holds the six ament_python packages,
# /ws/install what `colcon build` made of them (copies, not symlinks).
# The entrypoint sources ROS and the workspace, then runs the command, so
#   docker run --rm mtd ros2 run mtd_sensor_agent agent --ros-args ...
# works as it does on a sourced machine. docker/compose.yaml starts a whole run.
FROM ros:jazzy

SHELL ["/bin/bash", "-o", "pipefail", "-c"]
ENV DEBIAN_FRONTEND=noninteractive \
    PYTHONUNBUFFERED=1

# The Python dependencies apt has (the rosdep keys python3-numba,
# python3-numpy, python3-shapely, python3-yaml, python3-matplotlib of
# mtd_core), and pip for those it has not.
RUN apt-get update \
 && apt-get install -y --no-install-recommends \
      python3-numba \
      python3-numpy \
      python3-shapely \
      python3-yaml \
      python3-matplotlib \
      python3-pip \
 && rm -rf /var/lib/apt/lists/*

# mcap (the bag writer in mtd_interfaces, python3-mcap in package.xml),
# mcap-ros2-support and foxglove-sdk (the Foxglove bridge, and the command
# line the launch file parses its arguments with) are on PyPI only.
# requirements.txt is the constraints file, so they and what they pull in
# (lz4, zstandard) get exactly the versions the development venv pins.
# --break-system-packages: Ubuntu 24.04 marks its Python as externally
# managed; pip installs to /usr/local.
COPY requirements.txt /tmp/requirements.txt
RUN python3 -m pip install --break-system-packages --no-cache-dir \
      -c /tmp/requirements.txt mcap mcap-ros2-support foxglove-sdk \
 && rm /tmp/requirements.txt

# gymnasium and pettingzoo (mtd_core.env, the learning environment; the
# rosdep keys python3-gymnasium and python3-pettingzoo) are on PyPI only.
# --no-deps with what they pull in listed: their numpy requirement is met
# by apt's numpy, which pip must not replace with the venv's pin.
COPY requirements.txt /tmp/requirements.txt
RUN python3 -m pip install --break-system-packages --no-cache-dir --no-deps \
      -c /tmp/requirements.txt gymnasium pettingzoo farama-notifications cloudpickle typing_extensions \
 && rm /tmp/requirements.txt

WORKDIR /ws
COPY src/ /ws/src/

# Whatever else the package.xml files name. python3-mcap, python3-gymnasium
# and python3-pettingzoo are skipped: they were installed by pip above, and
# rosdep must not install an unpinned copy (or fail on a key it cannot
# resolve).
RUN apt-get update \
 && rosdep update --rosdistro "$ROS_DISTRO" \
 && rosdep install --from-paths src --ignore-src --rosdistro "$ROS_DISTRO" -y \
      --skip-keys "python3-mcap python3-gymnasium python3-pettingzoo" \
 && rm -rf /var/lib/apt/lists/*

RUN source "/opt/ros/$ROS_DISTRO/setup.bash" \
 && colcon build --event-handlers console_cohesion+ \
 && rm -rf build log

COPY docker/entrypoint.sh /entrypoint.sh
RUN chmod 755 /entrypoint.sh
ENTRYPOINT ["/entrypoint.sh"]
CMD ["bash"]
