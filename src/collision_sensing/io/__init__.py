"""Log I/O: read MCAP / ROS 1 / ROS 2 logs into a `Recording`, write logs and annotated MCAP."""

from __future__ import annotations

from .logwrite import DEFAULT_TOPICS, write_log

__all__ = ["DEFAULT_TOPICS", "write_log"]
