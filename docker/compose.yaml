# One distributed mtd run, one container per node: the same graph
# `mtd launch` starts (mtd_bringup.launch.node_commands), with the same node
# names and parameters. From the repository root:
#
#   docker compose -f docker/compose.yaml up --build
#   MTD_ALGORITHM=parker MTD_CASE=unknown MTD_SEED=3 docker compose -f docker/compose.yaml up
#
# Every container exits when the run ends (the world after its last step,
# the agents and the evaluator on its `end` event), so `up` returns then.
# The evaluator writes the summary and the MCAP bag to ../runs (repo/runs).
#
# Choices (all ${VAR:-default}; the defaults are the same everywhere):
#   MTD_SCENARIO       bundled scenario name, resolved inside the installed
#                      mtd_core package. It must have 5 sensors, one per
#                      agent service below (every bundled one but sensors7).
#   MTD_CASE           known | unknown
#   MTD_ALGORITHM      sj | krishna | parker | local | random | stationary
#   MTD_SEED, MTD_RUN  integers; MTD_RUN is the run index within a seed
#   MTD_STEPS          measured steps, 0 = the scenario's
#   MTD_WARMUP         warm-up steps, -1 = the scenario's
#   MTD_AGENT_TIMEOUT  seconds the world waits for an agent; write a float (2.0,
#                      not 2): the parameter is declared as a double
#   ROS_DOMAIN_ID      0 by default; `mtd launch` leases 1..101 only, so a
#                      concurrent launch on the host never shares it
#   MTD_PEER_TIMEOUT   seconds an agent waits for a silent peer: half of
#                      MTD_AGENT_TIMEOUT, as `mtd launch` gives it
#   MTD_STARTUP_TIMEOUT seconds the world waits for its agents (120.0)
#   MTD_WORLD_TIMEOUT  seconds agents and evaluator wait for a silent world:
#                      three MTD_AGENT_TIMEOUTs, as `mtd launch` gives it
#   MTD_RUN_KEY_FILE   the run's secret key on the host, mounted read-only into
#                      every container (default ../runs/run.key). Make it first:
#                        (umask 077 && mkdir -p runs && head -c 32 /dev/urandom > runs/run.key)
#                      Every lockstep message is sealed with it (docs/security.md).
#
# The file is checked by tests/test_docker.py (Docker cannot run on the dev
# machine): every command is a `ros2 run` of a real executable with only
# parameters its node declares, one agent per sensor.

name: mtd

x-common: &common
  image: mtd
  build:
    context: ..
    dockerfile: docker/Dockerfile
  # Host networking and the host IPC namespace, together, on purpose.
  # Fast DDS (Jazzy's default RMW) decides two participants are on the same
  # host by hashing their network interfaces; with network_mode: host every
  # container hashes alike, so Fast DDS moves data through shared memory in
  # /dev/shm, which only works if the containers share one /dev/shm:
  # ipc: host. Host networking without ipc: host discovers peers but
  # delivers no data. The pair makes the containers behave like the
  # processes of `mtd launch` on one machine: localhost-only discovery
  # (nothing leaves the host), SHM transport, and host-side tools
  # (ros2 topic echo, Foxglove) see the graph in the same ROS_DOMAIN_ID.
  # (The alternative, a bridge network, works too but over UDP only, and
  # needs the default SUBNET discovery range.)
  network_mode: host
  ipc: host
  # Stopping (Ctrl-C, docker compose down): tini as PID 1 sends SIGINT to
  # the whole process group, so the node `ros2 run` started gets it, not only
  # `ros2 run` itself; rclpy nodes shut down cleanly on SIGINT.
  init: true
  stop_signal: SIGINT
  restart: "no"
  volumes:
    - ${MTD_RUN_KEY_FILE:-../runs/run.key}:/run/mtd/run.key:ro
  environment:
    ROS_DOMAIN_ID: ${ROS_DOMAIN_ID:-0}
    ROS_AUTOMATIC_DISCOVERY_RANGE: LOCALHOST
    PYTHONUNBUFFERED: "1"
    TINI_KILL_PROCESS_GROUP: "1"

services:
  world:
    <<: *common
    command: >-
      ros2 run mtd_world world --ros-args -r __node:=mtd_world
      -p scenario:=${MTD_SCENARIO:-standard}
      -p case:=${MTD_CASE:-known}
      -p seed:=${MTD_SEED:-1}
      -p run:=${MTD_RUN:-0}
      -p steps:=${MTD_STEPS:-0}
      -p warmup:=${MTD_WARMUP:--1}
      -p algorithm:=${MTD_ALGORITHM:-sj}
      -p agent_timeout:=${MTD_AGENT_TIMEOUT:-5.0}
      -p startup_timeout:=${MTD_STARTUP_TIMEOUT:-120.0}
      -p use_sim_time:=false
      -p run_key_file:=/run/mtd/run.key

  evaluator:
    <<: *common
    volumes:
      - ${MTD_RUN_KEY_FILE:-../runs/run.key}:/run/mtd/run.key:ro
      - ../runs:/ws/runs
    command: >-
      ros2 run mtd_evaluator evaluator --ros-args -r __node:=mtd_evaluator
      -p scenario:=${MTD_SCENARIO:-standard}
      -p case:=${MTD_CASE:-known}
      -p algorithm:=${MTD_ALGORITHM:-sj}
      -p seed:=${MTD_SEED:-1}
      -p run:=${MTD_RUN:-0}
      -p steps:=${MTD_STEPS:-0}
      -p warmup:=${MTD_WARMUP:--1}
      -p summary_path:=/ws/runs/${MTD_SCENARIO:-standard}-${MTD_CASE:-known}-${MTD_ALGORITHM:-sj}-seed${MTD_SEED:-1}-run${MTD_RUN:-0}.json
      -p bag_path:=/ws/runs/${MTD_SCENARIO:-standard}-${MTD_CASE:-known}-${MTD_ALGORITHM:-sj}-seed${MTD_SEED:-1}-run${MTD_RUN:-0}.mcap
      -p use_sim_time:=false
      -p startup_timeout:=${MTD_STARTUP_TIMEOUT:-120.0} -p world_timeout:=${MTD_WORLD_TIMEOUT:-15.0}
      -p run_key_file:=/run/mtd/run.key

  # One agent per sensor of the scenario, sensor_id 0..4.
  agent_0:
    <<: *common
    command: >-
      ros2 run mtd_sensor_agent agent --ros-args -r __node:=mtd_agent_0
      -p scenario:=${MTD_SCENARIO:-standard} -p algorithm:=${MTD_ALGORITHM:-sj}
      -p seed:=${MTD_SEED:-1} -p run:=${MTD_RUN:-0}
      -p sensor_id:=0 -p use_sim_time:=false
      -p peer_timeout:=${MTD_PEER_TIMEOUT:-2.5} -p world_timeout:=${MTD_WORLD_TIMEOUT:-15.0} -p run_key_file:=/run/mtd/run.key

  agent_1:
    <<: *common
    command: >-
      ros2 run mtd_sensor_agent agent --ros-args -r __node:=mtd_agent_1
      -p scenario:=${MTD_SCENARIO:-standard} -p algorithm:=${MTD_ALGORITHM:-sj}
      -p seed:=${MTD_SEED:-1} -p run:=${MTD_RUN:-0}
      -p sensor_id:=1 -p use_sim_time:=false
      -p peer_timeout:=${MTD_PEER_TIMEOUT:-2.5} -p world_timeout:=${MTD_WORLD_TIMEOUT:-15.0} -p run_key_file:=/run/mtd/run.key

  agent_2:
    <<: *common
    command: >-
      ros2 run mtd_sensor_agent agent --ros-args -r __node:=mtd_agent_2
      -p scenario:=${MTD_SCENARIO:-standard} -p algorithm:=${MTD_ALGORITHM:-sj}
      -p seed:=${MTD_SEED:-1} -p run:=${MTD_RUN:-0}
      -p sensor_id:=2 -p use_sim_time:=false
      -p peer_timeout:=${MTD_PEER_TIMEOUT:-2.5} -p world_timeout:=${MTD_WORLD_TIMEOUT:-15.0} -p run_key_file:=/run/mtd/run.key

  agent_3:
    <<: *common
    command: >-
      ros2 run mtd_sensor_agent agent --ros-args -r __node:=mtd_agent_3
      -p scenario:=${MTD_SCENARIO:-standard} -p algorithm:=${MTD_ALGORITHM:-sj}
      -p seed:=${MTD_SEED:-1} -p run:=${MTD_RUN:-0}
      -p sensor_id:=3 -p use_sim_time:=false
      -p peer_timeout:=${MTD_PEER_TIMEOUT:-2.5} -p world_timeout:=${MTD_WORLD_TIMEOUT:-15.0} -p run_key_file:=/run/mtd/run.key

  agent_4:
    <<: *common
    command: >-
      ros2 run mtd_sensor_agent agent --ros-args -r __node:=mtd_agent_4
      -p scenario:=${MTD_SCENARIO:-standard} -p algorithm:=${MTD_ALGORITHM:-sj}
      -p seed:=${MTD_SEED:-1} -p run:=${MTD_RUN:-0}
      -p sensor_id:=4 -p use_sim_time:=false
      -p peer_timeout:=${MTD_PEER_TIMEOUT:-2.5} -p world_timeout:=${MTD_WORLD_TIMEOUT:-15.0} -p run_key_file:=/run/mtd/run.key
