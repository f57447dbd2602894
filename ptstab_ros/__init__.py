"""Bounded prescribed-time stabilization (Xie & Zhou) for ROS 2: numerics in ptstab_ros.core."""
__version__ = "0.1.0"
