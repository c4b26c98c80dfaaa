"""Recorder node: every topic of the stack, raw, into a rosbag2 directory with MCAP storage.

Subscribes to each topic of :data:`ds_msgs_py.topics.TOPICS` (but its own status) with the topic's own QoS (latched
topics transient-local, so the mission and statuses published before the recorder matched are
recorded too) and takes the CDR bytes without deserialising them (``raw=True``). Messages are
logged at their receive time (system clock, ns), as ``ros2 bag record`` does.

Every flush it publishes ``/ds/recorder_status`` with the messages on record per topic (the
launcher waits for the recorder to catch up before it stops the stack). The bag is written in
chunks of ``chunk_bytes`` that are also closed every ``flush_period`` seconds of wall clock, so
a recorder killed with SIGKILL leaves a file from which the ``mcap`` reader recovers everything
up to the last flush (:func:`ds_mission.bag.read_bag`). SIGINT and SIGTERM shut the node down
cleanly and finalise the bag (summary, footer, ``metadata.yaml``).
"""

from __future__ import annotations

import ds_msgs_py  # noqa: F401  (loopback discovery before rclpy loads)

import time
from dataclasses import dataclass
from functools import partial
from pathlib import Path

from diagnostic_msgs.msg import DiagnosticStatus

from ds_mission.bag import DEFAULT_CHUNK_BYTES, BagWriter
from ds_mission.exit_codes import fail
from ds_msgs_py.node_tools import (RefusedInput, StackNode, declare_config, node_arguments, publisher, run_node,
                                   subscription)
from ds_msgs_py.status import RECORDER_STATUS_NAME, Status, pack_status
from ds_msgs_py.topics import RECORDER, TOPICS


@dataclass(frozen=True)
class RecorderConfig:
    """Parameters of the recorder (ROS parameters of the same names)."""

    out: str = ""  # bag directory to create (must not exist); "" -> runs/bags/<date-time>
    chunk_bytes: int = DEFAULT_CHUNK_BYTES  # close a chunk once it holds this many bytes
    flush_period: float = 0.5  # s wall clock between forced chunk flushes (bounds a SIGKILL's loss)
    topics: tuple[str, ...] = ()  # topics to record; () = all of the stack's but the recorder's own


def default_bag_path() -> Path:
    return Path("runs") / "bags" / time.strftime("flight_%Y%m%d_%H%M%S")


class RecorderNode(StackNode):
    """Raw subscriptions -> :class:`BagWriter`; see the module docstring."""

    def __init__(self, **node_kwargs) -> None:
        super().__init__("ds_recorder", **node_kwargs)
        self.cfg = declare_config(self, RecorderConfig)
        names = self.cfg.topics or tuple(n for n, spec in TOPICS.items() if spec.publisher != RECORDER)
        unknown = [n for n in names if n not in TOPICS]
        if unknown:
            raise RefusedInput(f"unknown topics {unknown}; known: {list(TOPICS)}")
        self.path = Path(self.cfg.out) if self.cfg.out else default_bag_path()
        try:
            self.writer: BagWriter | None = BagWriter(self.path, [TOPICS[n] for n in names], self.cfg.chunk_bytes)
        except Exception as exc:  # rosbags raises WriterError for an existing path, OSError for others
            raise RefusedInput(f"cannot create the bag {self.path}: {exc}") from None
        for name in names:
            subscription(self, name, self._writer_for(name), raw=True)
        self.status_pub = publisher(self, "/ds/recorder_status")
        self.create_timer(self.cfg.flush_period, self._flush)
        self.get_logger().info(f"recording {len(names)} topics to {self.path}")

    def _writer_for(self, topic: str):
        def write(data: bytes) -> None:
            if self.writer is not None:
                self.writer.write(topic, time.time_ns(), data)
        return write

    def _flush(self) -> None:
        """Hand the pending chunk to the OS and say how much is on record."""
        if self.writer is None:
            return
        self.writer.flush()
        values = {"path": str(self.path), **self.writer.counts}
        self.status_pub.publish(pack_status(Status(DiagnosticStatus.OK, RECORDER_STATUS_NAME,
                                                   f"{sum(self.writer.counts.values())} messages", values)))

    def close(self) -> None:
        """Finalise the bag (called once on shutdown)."""
        if self.writer is None:
            return
        writer, self.writer = self.writer, None
        writer.close()
        total = sum(writer.counts.values())
        self.get_logger().info(f"bag {self.path} closed: {total} messages")


def main(args: list[str] | None = None) -> int:
    """``ds-recorder --out runs/bags/flight`` (or ``--ros-args -p out:=runs/bags/flight``)"""
    return run_node(RecorderNode, node_arguments(args, RecorderConfig), partial(fail, "ds-recorder"))


if __name__ == "__main__":
    raise SystemExit(main())
