# The lambda robot stack on the official ROS 2 Jazzy image: the same workspace and `ros2 run`
# entry points as the README's venv set-up, with ROS from the image's apt packages instead of
# PyPI wheels. Checked without a Docker engine only (tests/test_container.py).
FROM ros:jazzy-ros-base

RUN apt-get update && apt-get install -y --no-install-recommends \
        python3-pip python3-numpy python3-scipy python3-yaml python3-matplotlib \
        ros-jazzy-diagnostic-msgs ros-jazzy-visualization-msgs ros-jazzy-rosgraph-msgs \
    && rm -rf /var/lib/apt/lists/*
# mcap, mcap-ros2-support, exudyn (the exact plant), pydantic 2 and the analysis's tables
# (pandas, pyarrow) are not packaged for apt at these versions; same versions as requirements.txt
RUN pip3 install --break-system-packages mcap==1.6.0 mcap-ros2-support==0.6.0 exudyn==1.13.6 \
        pydantic==2.10.6 pydantic-core==2.27.2 pandas==2.3.3 pyarrow==27.0.0

WORKDIR /ws
COPY ros2_ws/src /ws/src
RUN . /opt/ros/jazzy/setup.sh && colcon build --symlink-install --cmake-args -DBUILD_TESTING=OFF

COPY docker/entrypoint.sh /entrypoint.sh
ENTRYPOINT ["/entrypoint.sh"]
CMD ["ros2", "run", "lambda_bringup", "model_report"]
