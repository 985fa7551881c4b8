"""ROS-free definitions shared by every SGI package."""
