# rosdep keys the package.xml files use that the ROS rosdep database (rosdistro) does not
# define (checked against rosdep/python.yaml and base.yaml of ros/rosdistro): apt packages of
# Ubuntu 24.04 and Debian. Register once per machine (README, "In the lab"):
#   echo "yaml file://$PWD/ros_ws/rosdep.yaml" | sudo tee /etc/ros/rosdep/sources.list.d/50-sgi.list
#   rosdep update
# The PyPI-only packages (mcap, mcap-ros2-support, rosbags, foxglove-sdk) have no key here:
# rosdep would pip-install them into the system Python, which Ubuntu 24.04 refuses (PEP 668);
# requirements-lab.txt installs them into a venv instead.
python3-zstandard:
  debian: [python3-zstandard]
  ubuntu: [python3-zstandard]
python3-lz4:
  debian: [python3-lz4]
  ubuntu: [python3-lz4]
