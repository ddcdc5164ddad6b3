"""Robot backends behind one interface: the PyBullet simulation and (later) a serial robot."""

from .base import Command, Reading, RobotBackend, as_command

__all__ = ["Command", "Reading", "RobotBackend", "as_command"]
