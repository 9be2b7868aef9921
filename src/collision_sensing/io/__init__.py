"""Log I/O: read MCAP / ROS 1 / ROS 2 logs into a `Recording`, write logs, annotated MCAP, CSVs.

Reading (`open_log`): the format comes from the content (MCAP magic, `#ROSBAG V2.0`, a directory
with metadata.yaml, the sqlite3 header). MCAP chunks and ROS 1 chunks are streamed once; each
channel's payloads are located from the message / index-data records as numpy offsets and
decoded in bulk when their layout is fixed (`rosmsg`, `decode`), falling back to rosbags per
message otherwise. Damage at the end is read up to, with a `LogWarning`.

Annotated MCAP (`write_annotated`): MCAP inputs are copied record by record (chunks and message
indexes byte-for-byte); ROS 2 bags become ros2-profile MCAP (CDR). A ROS 1 bag becomes a
ros1-profile MCAP: copied messages keep their ROS 1 bytes and the new channels are ROS 1 encoded
too (Foxglove and the mcap readers take it; rosbags' AnyReader reads only ros2-profile MCAP).
"""

from __future__ import annotations

from importlib import import_module
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from .channels import ChannelInfo, resolve_roles
    from .logwrite import DEFAULT_TOPICS, write_log
    from .open import LogInfo, LogWarning, inspect_log, list_channels, open_log
    from .tables import read_events_csv, read_samples_csv, write_events_csv, write_samples_csv
    from .writer import write_annotated

#: Where each public name lives: loaded on first use, so that importing one io module (say
#: io.atomic) does not load every reader and writer (and numba with them): start-up time.
_WHERE = {
    "ChannelInfo": "channels",
    "resolve_roles": "channels",
    "DEFAULT_TOPICS": "logwrite",
    "write_log": "logwrite",
    "LogInfo": "open",
    "LogWarning": "open",
    "inspect_log": "open",
    "list_channels": "open",
    "open_log": "open",
    "read_events_csv": "tables",
    "read_samples_csv": "tables",
    "write_events_csv": "tables",
    "write_samples_csv": "tables",
    "write_annotated": "writer",
}


def __getattr__(name: str) -> Any:
    where = _WHERE.get(name)
    if where is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(import_module(f".{where}", __name__), name)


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
