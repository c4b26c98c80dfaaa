"""Latency probe, loaded by every node process that benchmarks/latency_trace.py starts (it puts
this directory on PYTHONPATH): timestamps (CLOCK_MONOTONIC, shared by all processes) each publish
and each receipt of the decision chain's topics and writes them to $DS_LATENCY_TRACE_DIR when the
process exits, with the duration of every garbage collection after the node froze its start-up
objects. Nothing here changes what a node does."""

import atexit
import gc
import json
import os
import sys
import time

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")  # as ds_msgs_py does, before rclpy loads

TOPICS = {"/ds/state_vector", "/ds/observation", "/ds/action"}
_events: list = []
_collections: list = []  # (generation, seconds) of each collection after the node froze its start-up objects
_started = [0.0]


def _on_collection(phase, info):
    if phase == "start":
        _started[0] = time.perf_counter()
    elif gc.get_freeze_count() > 0:
        _collections.append((info["generation"], time.perf_counter() - _started[0]))


def _key(topic, msg):
    """The decision a message belongs to: its stamp in ns (the state vector carries t in data[8])."""
    if topic == "/ds/state_vector":
        return round(msg.data[8] * 1e9)
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def _install():
    import rclpy.node
    import rclpy.publisher

    publish = rclpy.publisher.Publisher.publish

    def timed_publish(self, msg):
        if self.topic_name in TOPICS:
            _events.append(("pub", self.topic_name, _key(self.topic_name, msg), time.monotonic()))
        return publish(self, msg)

    create_subscription = rclpy.node.Node.create_subscription

    def timed_subscription(self, msg_type, topic, callback, *args, **kwargs):
        if topic in TOPICS:
            def timed(msg, _callback=callback, _topic=topic):
                _events.append(("sub", _topic, _key(_topic, msg), time.monotonic()))
                return _callback(msg)
            callback = timed
        return create_subscription(self, msg_type, topic, callback, *args, **kwargs)

    rclpy.publisher.Publisher.publish = timed_publish
    rclpy.node.Node.create_subscription = timed_subscription


def _dump():
    folder = os.environ.get("DS_LATENCY_TRACE_DIR")
    if folder and (_events or _collections):
        name = os.path.basename(sys.argv[0]).removesuffix(".py")
        with open(os.path.join(folder, f"{name}_{os.getpid()}.json"), "w") as f:
            json.dump(_events, f)
        with open(os.path.join(folder, f"{name}_{os.getpid()}.gc"), "w") as f:
            json.dump(_collections, f)


if os.environ.get("DS_LATENCY_TRACE_DIR"):
    _install()
    gc.callbacks.append(_on_collection)
    atexit.register(_dump)
