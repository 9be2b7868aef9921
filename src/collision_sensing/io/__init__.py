"""Log I/O: read MCAP / ROS 1 / ROS 2 logs into a `Recording`, write logs, annotated MCAP, CSVs."""

from __future__ import annotations

from .channels import ChannelInfo, resolve_roles
from .logwrite import DEFAULT_TOPICS, write_log
from .open import LogInfo, LogWarning, inspect_log, list_channels, open_log
from .tables import read_events_csv, read_samples_csv, write_events_csv, write_samples_csv
from .writer import write_annotated

__all__ = [
    "DEFAULT_TOPICS",
    "ChannelInfo",
    "LogInfo",
    "LogWarning",
    "inspect_log",
    "list_channels",
    "open_log",
    "read_events_csv",
    "read_samples_csv",
    "resolve_roles",
    "write_annotated",
    "write_events_csv",
    "write_log",
    "write_samples_csv",
]
