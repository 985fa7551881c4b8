"""Bring-up of the SGI graphs: the launch files, ``sgi_lab`` (the same graphs without the
ROS 2 launch package) and the optional live view for Foxglove."""
