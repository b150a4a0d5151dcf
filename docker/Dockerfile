# The gait node graph on ROS 2 Jazzy (Ubuntu 24.04). Build from the repository root:
#   docker build -f docker/Dockerfile -t gait-mpc:jazzy .
FROM ros:jazzy

SHELL ["/bin/bash", "-o", "pipefail", "-c"]
ENV DEBIAN_FRONTEND=noninteractive \
    PIP_NO_CACHE_DIR=1

# pip for the packages below; the Foxglove bridge and rosbag2's MCAP plugin (ros2 bag info).
RUN apt-get update \
 && apt-get install -y --no-install-recommends \
      python3-pip \
      ros-jazzy-foxglove-bridge \
      ros-jazzy-rosbag2-storage-mcap \
 && rm -rf /var/lib/apt/lists/*

WORKDIR /ws
COPY ros_ws/src src

# System and ROS dependencies from the package.xml files (numpy, scipy, matplotlib, messages).
RUN apt-get update \
 && rosdep update --rosdistro jazzy \
 && rosdep install --from-paths src --ignore-src -y --rosdistro jazzy \
 && rm -rf /var/lib/apt/lists/*

# Python packages without a rosdep key (ranges as in requirements.txt). Ubuntu 24.04 marks
# the system Python as externally managed, hence --break-system-packages (the image is
# single-purpose; pip installs to /usr/local and keeps apt's numpy/scipy).
RUN pip3 install --break-system-packages \
      'casadi>=3.6.5,<3.9' \
      'rosbags>=0.10,<0.12' \
      'mcap>=1.2,<2' \
      'mcap-ros2-support>=0.5,<1' \
      'ezc3d>=1.5,<2' \
      'tqdm>=4.66,<5' \
      'foxglove-sdk>=0.30,<0.31' \
      'dask[distributed]>=2024.1,<2027' \
      'threadpoolctl>=3.1,<4'

RUN source /opt/ros/jazzy/setup.bash \
 && colcon build --symlink-install

COPY docker/entrypoint.sh /entrypoint.sh
RUN chmod +x /entrypoint.sh
ENTRYPOINT ["/entrypoint.sh"]
CMD ["ros2", "launch", "gait_bringup", "gait.launch.py"]
