"""The threshold controller's rule and configuration.

ROS-free: shared by the controller node, the DEM trial and the analysis.
"""
