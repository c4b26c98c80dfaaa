"""Play a recorded bag back onto the ROS graph, and feed its observations to a policy node.

:class:`BagPlayer` publishes every recorded message (CDR bytes, unchanged) on its topic with the
topic's QoS, keeping the recorded spacing scaled by ``rate`` or as fast as possible; the bag's
``/clock`` (recorded every physics step) goes out with it, so tools on ``use_sim_time`` follow
the flight. :class:`ObservationFeeder` is the hardware-in-the-loop half of
``scripts/compare_policy.py``: it sends the recorded observations one at a time to whatever
policy node listens on ``/ds/observation`` and collects each answer.
"""

from __future__ import annotations

import ds_msgs_py  # noqa: F401  (loopback discovery before rclpy loads)

import importlib
import time
from typing import Any

import numpy as np
from rclpy.duration import Duration
from rclpy.publisher import Publisher

from ds_mission.bag import BagRecord
from ds_msgs_py.node_tools import StackNode, publisher, subscription
from ds_msgs_py.topics import STREAM_QOS, TOPICS, stamp_ns


def message_class(type_name: str) -> type:
    """``nav_msgs/msg/Odometry`` -> the rclpy message class."""
    package, _, name = type_name.split("/")
    return getattr(importlib.import_module(f"{package}.msg"), name)


class BagPlayer(StackNode):
    """Publishes ``records`` (in log-time order) with their recorded timing / ``rate``."""

    def __init__(self, records: list[BagRecord], rate: float | None, wait_for_subscribers: int = 0) -> None:
        super().__init__("ds_replay")
        self.records = records
        self.rate = rate
        self.pubs: dict[str, Publisher] = {}
        for topic, msgtype in dict.fromkeys((r.topic, r.msgtype) for r in records):
            if topic in TOPICS:
                self.pubs[topic] = publisher(self, topic)
            else:
                self.pubs[topic] = self.create_publisher(message_class(msgtype), topic, STREAM_QOS)
        self.wait_for_subscribers = wait_for_subscribers
        self.index = 0
        self.started: float | None = None
        self.create_timer(0.001, self._tick)

    def _ready(self) -> bool:
        return all(p.get_subscription_count() >= self.wait_for_subscribers for p in self.pubs.values())

    def _tick(self) -> None:
        if self.started is None:
            if not self._ready():
                return
            self.started = time.monotonic()
        t0 = self.records[0].log_time_ns if self.records else 0
        while self.index < len(self.records):
            record = self.records[self.index]
            if self.rate is not None:
                due = self.started + (record.log_time_ns - t0) * 1e-9 / self.rate
                if time.monotonic() < due:
                    return
            self.pubs[record.topic].publish(record.data)
            self.index += 1

    def finished(self) -> bool:
        return self.index >= len(self.records)

    def wait_for_delivery(self, timeout_s: float) -> bool:
        """Block until every subscriber acknowledged everything published (reliable topics)."""
        deadline = time.monotonic() + timeout_s
        return all(p.wait_for_all_acked(Duration(seconds=max(0.0, deadline - time.monotonic())))
                   for p in self.pubs.values())


class ObservationFeeder(StackNode):
    """Sends recorded ``/ds/observation`` messages one by one and records each ``/ds/action``."""

    def __init__(self, observations: list[Any], answer_timeout: float) -> None:
        super().__init__("ds_observation_feeder")
        self.observations = observations  # rclpy JointState messages
        self.answer_timeout = answer_timeout
        self.pub = publisher(self, "/ds/observation")
        subscription(self, "/ds/action", self._on_action)
        self.actions = np.full((len(observations), 2), np.nan)
        self.round_trips: list[float] = []  # s, observation published -> its action received
        self.index = 0
        self.sent_at = 0.0
        self.create_timer(0.005, self._tick)

    def _send(self) -> None:
        self.sent_at = time.monotonic()
        self.pub.publish(self.observations[self.index])

    def _tick(self) -> None:
        """Start once the policy matched; skip an observation the policy did not answer in time."""
        if self.finished() or self.pub.get_subscription_count() == 0:
            return
        if self.sent_at == 0.0 or time.monotonic() - self.sent_at > self.answer_timeout:
            if self.sent_at:
                self.get_logger().warning(f"no answer to observation {self.index}")
                self.index += 1
            if not self.finished():
                self._send()

    def _on_action(self, msg) -> None:
        if self.finished() or stamp_ns(msg.header.stamp) != stamp_ns(self.observations[self.index].header.stamp):
            return
        self.round_trips.append(time.monotonic() - self.sent_at)
        self.actions[self.index] = (msg.vector.x, msg.vector.y)
        self.index += 1
        if not self.finished():
            self._send()

    def finished(self) -> bool:
        return self.index >= len(self.observations)
