"""Example integrations written only against standard ROS messages."""
