"""Live view: every topic of the running stack served to Foxglove over a WebSocket.

A node subscribes to each topic of :data:`ds_msgs_py.topics.TOPICS` raw (CDR bytes, the topic's
own QoS) and logs every message, unchanged, on a Foxglove SDK channel of the same name with the
``ros2msg`` schema of its type (the definition rosbag2 stores in MCAP files, from the rosbags type
store) and ``cdr`` encoding, so the Foxglove app decodes it as it decodes our bags. The
WebSocket server listens on ``host``:``port`` (default 127.0.0.1:8765, loopback); open it in
Foxglove with "Open connection" -> ``ws://127.0.0.1:8765`` and load ``docs/foxglove/layout.json``.
``python scripts/run_stack.py --live`` starts it with the stack.
"""

from __future__ import annotations

import ds_msgs_py  # noqa: F401  (loopback discovery before rclpy loads)

import time
from dataclasses import dataclass
from functools import partial

import foxglove
from rosbags.typesys import Stores, get_typestore

from ds_mission.exit_codes import fail
from ds_msgs_py.node_tools import RefusedInput, StackNode, declare_config, node_arguments, run_node, subscription
from ds_msgs_py.topics import TOPICS


@dataclass(frozen=True)
class LiveConfig:
    """Parameters of the live-view node (ROS parameters of the same names)."""

    host: str = "127.0.0.1"  # WebSocket address; anything but loopback is the user's explicit choice
    port: int = 8765  # TCP port, 0 (any free one) to 65535

    def __post_init__(self) -> None:
        if not 0 <= self.port <= 65535:
            raise ValueError(f"port must be 0-65535 (0: any free port), got {self.port}")


def channels() -> dict[str, foxglove.Channel]:
    """A Foxglove channel per stack topic: ``ros2msg`` schema of the topic's type, ``cdr`` messages."""
    store = get_typestore(Stores.ROS2_JAZZY)
    out = {}
    for name, spec in TOPICS.items():
        definition, _ = store.generate_msgdef(spec.type_name, ros_version=2)
        schema = foxglove.Schema(name=spec.type_name, encoding="ros2msg", data=definition.encode())
        out[name] = foxglove.Channel(name, schema=schema, message_encoding="cdr")
    return out


class LiveNode(StackNode):
    """Raw subscriptions -> Foxglove channels; see the module docstring."""

    def __init__(self, **node_kwargs) -> None:
        super().__init__("ds_foxglove", **node_kwargs)
        self.cfg = declare_config(self, LiveConfig)
        try:
            self.server = foxglove.start_server(name="soaring-autopilot", host=self.cfg.host, port=self.cfg.port)
        except Exception as exc:  # the SDK raises its own error for a port in use
            raise RefusedInput(f"cannot serve on {self.cfg.host}:{self.cfg.port}: {exc}") from None
        self.channels = channels()
        self.forwarded = 0
        for name in TOPICS:
            subscription(self, name, self._forwarder(name), raw=True)
        self.get_logger().info(f"Foxglove live view on ws://{self.cfg.host}:{self.server.port}")

    def _forwarder(self, name: str):
        channel = self.channels[name]

        def forward(data: bytes) -> None:
            channel.log(data, log_time=time.time_ns())
            self.forwarded += 1

        return forward

    def close(self) -> None:
        self.server.stop()


def main(args: list[str] | None = None) -> int:
    """``ds-foxglove-live [--port 8765] [--host 127.0.0.1]``"""
    return run_node(LiveNode, node_arguments(args, LiveConfig), partial(fail, "ds-foxglove-live"))


if __name__ == "__main__":
    raise SystemExit(main())
