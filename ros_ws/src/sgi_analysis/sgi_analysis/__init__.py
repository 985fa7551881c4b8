"""Offline analysis of recorded trials (plain Python, no rclpy): bags -> tables and figures.

``bag_io`` reads a bag into arrays, ``metrics`` computes one trial's numbers and curves,
``aggregate`` combines repetitions of a condition, ``figures`` draws the paper's figures,
``report`` (CLI ``report``) and ``whatif`` (CLI ``whatif``) are the entry points.
"""
