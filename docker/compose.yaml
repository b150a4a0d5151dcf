# The gait node graph and a Foxglove bridge (ws://localhost:8765). From this directory:
#   MOCAP_FILE=/data/cmu/<trial>.bvh docker compose up --build
# MOCAP_DIR (default ../../shared/data/mocap) is mounted read-only at /data; bags go to ./runs.
# Without MOCAP_FILE the graph walks the bundled default gait.
name: gait

x-ros: &ros
  image: gait-mpc:jazzy
  environment:
    ROS_DOMAIN_ID: ${ROS_DOMAIN_ID:-0}
  ipc: host          # Fast DDS shared-memory transport between the two containers

services:
  graph:
    <<: *ros
    build:
      context: ..
      dockerfile: docker/Dockerfile
    command:
      - ros2
      - launch
      - gait_bringup
      - gait.launch.py
      - mocap_file:=${MOCAP_FILE:-}
      - output_dir:=/runs/${RUN_NAME:-bag}
      - phases:=${PHASES:-seed}
      - timing:=${TIMING:-lockstep}
    volumes:
      - ${MOCAP_DIR:-../../shared/data/mocap}:/data:ro
      - ./runs:/runs
    stop_signal: SIGINT
    stop_grace_period: 30s

  foxglove:
    <<: *ros
    command: [ros2, launch, foxglove_bridge, foxglove_bridge_launch.xml, port:=8765]
    ports:
      - "8765:8765"
    depends_on:
      - graph
