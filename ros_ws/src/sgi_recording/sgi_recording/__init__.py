"""rosbag2-compatible MCAP recording."""
