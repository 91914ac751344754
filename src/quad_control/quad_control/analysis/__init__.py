"""Bag-based analysis of quadrotor runs: metrics tables, plots and the ``quad-analyze`` CLI.

Reads rosbag2 bags with rosbags only (no rclpy), so it runs anywhere numpy and matplotlib do.
"""

from quad_control.analysis.report import RunReport, analyze

__all__ = ["RunReport", "analyze"]
