"""What every node of the stack shares: typed configs as ROS parameters, the start gate, and
the ``main()`` loop (:func:`ros_session`: ``rclpy.init`` ... ``try_shutdown`` with SIGINT and SIGTERM as a
stop request; :func:`spin_until`).

A node's configuration is a frozen dataclass of scalars (float, int, bool, str) and string
lists; each field is a ROS parameter of the same name, so a node runs alike from the command
line (``--ros-args -p name:=value``) and inside one process (``parameter_overrides``).
"""

from __future__ import annotations

import contextlib
import copy
import dataclasses
import gc
import json
import os
import signal
import sys
import threading
import typing
from typing import Any, Callable, Iterable, Iterator, TypeVar

import rclpy
from rclpy._rclpy_pybind11 import RCLError
from rclpy.exceptions import InvalidParameterTypeException
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.publisher import Publisher
from rclpy.signals import SignalHandlerOptions
from rclpy.subscription import Subscription

from ds_msgs_py.ros_env import DISCOVERY_RANGE, checked_network_opt_in, chosen_domain_id
from ds_msgs_py.topics import TOPICS

C = TypeVar("C")


class RefusedInput(ValueError):
    """Input a node cannot start with (a parameter, a policy file): its constructor raises this
    with the reason, and :func:`run_node` says it in one line and exits with the refusal code."""


def declare_config(node: Node, cls: type[C]) -> C:
    """Declare one parameter per field of the dataclass ``cls`` and build it from their values;
    :class:`RefusedInput` for a value of the wrong type (``--ros-args -p rtf:=fast``) or one the
    dataclass's own check (a ``ValueError`` of its ``__post_init__``) refuses."""
    hints = typing.get_type_hints(cls)
    values: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()  # type: ignore[misc]
        try:
            if hints[f.name] in (tuple[str, ...], list[str]):
                param = node.declare_parameter(f.name, list(default) or [""]).value
                values[f.name] = tuple(v for v in param if v)
            elif hints[f.name] is float:
                values[f.name] = float(node.declare_parameter(f.name, float(default)).value)
            else:
                values[f.name] = node.declare_parameter(f.name, default).value
        except InvalidParameterTypeException as exc:
            raise RefusedInput(f"parameter {f.name} must be of type {type(default).__name__}: {exc}") from None
    try:
        return cls(**values)
    except ValueError as exc:
        raise RefusedInput(str(exc)) from None


def _ros_value(value: Any) -> Any:
    """A config value as a ROS parameter value; an empty string list travels as ``[""]`` (ROS
    cannot type an empty array), which :func:`declare_config` reads back as ``()``."""
    if isinstance(value, tuple):
        return list(value) or [""]
    return value


def config_overrides(config: Any) -> list[Parameter]:
    """``parameter_overrides`` that make :func:`declare_config` rebuild ``config``."""
    return [Parameter(f.name, value=_ros_value(getattr(config, f.name))) for f in dataclasses.fields(config)]


def _parameter_text(value: Any) -> str:
    """``value`` as rcl reads the ``TEXT`` of ``-p name:=TEXT`` (YAML)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, str)):
        return json.dumps(value)  # quoted: a YAML string even if it looks like a number or a mapping
    return repr(value)


def config_arguments(config: Any) -> list[str]:
    """``--ros-args -p name:=value ...`` command-line arguments for ``config``."""
    args = ["--ros-args"]
    for f in dataclasses.fields(config):
        args += ["-p", f"{f.name}:={_parameter_text(_ros_value(getattr(config, f.name)))}"]
    return args


class StackNode(Node):
    """A lean node of the stack: no parameter services unless asked for (the policy node needs
    them to swap checkpoints), no type-description service. Every service is one more entity the
    executor rebuilds its wait set with on each wake-up."""

    def __init__(self, name: str, parameter_services: bool = False, **node_kwargs: Any) -> None:
        overrides = [*(node_kwargs.pop("parameter_overrides", None) or []),
                     Parameter("start_type_description_service", value=False)]
        super().__init__(name, start_parameter_services=parameter_services, parameter_overrides=overrides,
                         **node_kwargs)


def publisher(node: Node, name: str) -> Publisher:
    """A publisher on the stack topic ``name`` with the topic's type and QoS.

    Without rclpy's default QoS-event handlers: every endpoint of the stack takes its QoS from
    :data:`TOPICS`, and each handler is one more entity the executor rebuilds its wait set with
    on every wake-up (about a third of the in-process cost per message).
    """
    spec = TOPICS[name]
    return node.create_publisher(spec.msg_type, name, spec.qos,
                                 event_callbacks=PublisherEventCallbacks(use_default_callbacks=False))


def subscription(node: Node, name: str, callback: Callable[[Any], None], raw: bool = False) -> Subscription:
    """A subscription to the stack topic ``name`` (``raw``: the callback gets CDR bytes)."""
    spec = TOPICS[name]
    return node.create_subscription(spec.msg_type, name, callback, spec.qos, raw=raw,
                                    event_callbacks=SubscriptionEventCallbacks(use_default_callbacks=False))


class StartGate:
    """Holds a node's first lockstep output until every role of the stack that subscribes to
    its topics has matched (a publisher's first messages are lost otherwise)."""

    def __init__(self, publishers: dict[str, Any], roles: Iterable[str]) -> None:
        roles = tuple(roles)
        self._needs = {name: (pub, TOPICS[name].required_subscribers(roles)) for name, pub in publishers.items()}
        self.open = False

    def missing(self) -> list[str]:
        """Topics still short of subscribers, as ``name (have/need)``."""
        out = []
        for name, (pub, need) in self._needs.items():
            have = pub.get_subscription_count()
            if have < need:
                out.append(f"{name} ({have}/{need})")
        return out

    def check(self) -> bool:
        """True (and stays true) once everything matched."""
        if not self.open:
            self.open = not self.missing()
        return self.open


class GatedPublisher:
    """A stack publisher that holds its first messages until the topic's subscribers of the stack
    matched (retrying on a short timer that is removed once they have), then publishes directly."""

    def __init__(self, node: Node, name: str, roles: Iterable[str]) -> None:
        self.node = node
        self.pub = publisher(node, name)
        self.gate = StartGate({name: self.pub}, roles)
        self.held: list[Any] = []
        self._retry = None

    def publish(self, msg: Any) -> None:
        if not self.held and self.gate.check():
            self.pub.publish(msg)
            return
        self.held.append(copy.deepcopy(msg))  # held: a copy, as the caller may reuse the message
        self._flush()
        if self.held and self._retry is None:
            self._retry = self.node.create_timer(0.005, self._flush)

    def _flush(self) -> None:
        """Everything held, in order, once matched."""
        if not self.gate.check():
            return
        for msg in self.held:
            self.pub.publish(msg)
        self.held.clear()
        if self._retry is not None:
            self.node.destroy_timer(self._retry)
            self._retry = None


def make_executor() -> Executor:
    """The executor every node and launcher spins: rclpy's C++ ``EventsExecutor`` (callbacks
    dispatched from events, no wait set rebuilt in Python on every wake-up), or with
    ``DS_EXECUTOR=single`` the pure-Python ``SingleThreadedExecutor``."""
    if os.environ.get("DS_EXECUTOR", "events") == "single":
        return SingleThreadedExecutor()
    return EventsExecutor()


_STOP = threading.Event()  # set by SIGINT/SIGTERM inside a ros_session
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def stop_requested() -> bool:
    """Whether SIGINT or SIGTERM arrived during the current :func:`ros_session` (False outside one)."""
    return _STOP.is_set()


def _request_stop(signum: int, frame: Any) -> None:
    _STOP.set()


@contextlib.contextmanager
def ros_session(args: list[str] | None = None, domain_id: int | None = None) -> Iterator[None]:
    """``rclpy.init(args, domain_id)`` ... ``rclpy.try_shutdown()``, with SIGINT and SIGTERM as a stop
    request: the handlers (installed before ``init``, from the main thread; the previous ones come
    back afterwards) only set :func:`stop_requested`, and :func:`spin_until` returns at its next
    wake-up. rclpy's own handlers (not installed here) shut the context down from inside the signal,
    so a callback running at that moment failed ("publisher's context is invalid"), a node being
    built failed ("context is not valid") and the pybind11 executor could raise on a pending
    ``KeyboardInterrupt``: a Ctrl-C gave a traceback and exit 1 instead of a clean stop. Python's
    own ``KeyboardInterrupt`` is no better while processes start: one raised in an at-fork hook
    (``subprocess`` with ``preexec_fn`` runs them) is printed and dropped, so the Ctrl-C was lost.
    Here the context shuts down only after the caller's ``finally`` clauses (bag finalisation
    among them)."""
    _STOP.clear()
    main_thread = threading.current_thread() is threading.main_thread()
    previous = {sig: signal.signal(sig, _request_stop) for sig in STOP_SIGNALS} if main_thread else {}
    try:
        try:
            rclpy.init(args=args, domain_id=domain_id, signal_handler_options=SignalHandlerOptions.NO)
        except RCLError as exc:  # rcl refuses the command line: a -p it cannot parse, a bad ROS_DOMAIN_ID
            raise RefusedInput(f"rcl cannot start: {exc}") from None
        try:
            yield
        finally:
            rclpy.try_shutdown()
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        _STOP.clear()  # a stop request belongs to its session


def spin_until(executor: Executor, done: Callable[[], bool], timeout_sec: float = 0.05) -> None:
    """Spin ``executor`` until ``done()``, a stop request (:func:`ros_session`) or the context shuts
    down; ``timeout_sec`` bounds how long a stop request waits to be seen."""
    try:
        while rclpy.ok() and not stop_requested() and not done():
            executor.spin_once(timeout_sec=timeout_sec)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass


def _flag_text(kind: Any, text: str) -> str:
    """The ``-p`` text for ``--NAME TEXT`` of a config field of type ``kind``: a string stays a
    string (``--options '{"psi_t_deg": 90}'`` is JSON text, not a YAML mapping; ``--policy 1.5``
    a file name, not a number); a float field takes ``2`` as 2.0 (rcl would type it an integer);
    a string list takes ``a,b`` (or YAML ``[a, b]``). Text that is not of the field's type passes
    as it is, for :func:`declare_config` to refuse."""
    if kind is str:
        return _parameter_text(text)
    if kind is float:
        try:
            return _parameter_text(float(text))
        except ValueError:
            return text
    if kind in (tuple[str, ...], list[str]) and not text.lstrip().startswith("["):
        return _parameter_text([item.strip() for item in text.split(",") if item.strip()])
    return text


def node_arguments(argv: list[str] | None, config_cls: type) -> list[str]:
    """A node's command line as rclpy takes it: ``--NAME VALUE`` (or ``--NAME=VALUE``) for a field
    of the node's config becomes ``-p NAME:=VALUE`` in ``--ros-args`` (``VALUE`` typed as the field
    is: :func:`_flag_text`); the network opt-in flags (``--discovery``, ``--peers``, already
    applied by ``ds_msgs_py``'s import) are dropped; anything else passes as it is. ``argv`` None:
    ``sys.argv``."""
    _, rest = checked_network_opt_in(sys.argv if argv is None else list(argv))
    kinds = typing.get_type_hints(config_cls)
    params: list[str] = []
    out: list[str] = []
    items = iter(rest)
    for item in items:
        flag, equals, value = item.partition("=")
        name = flag[2:].replace("-", "_") if flag.startswith("--") else ""
        if name in kinds:
            params += ["-p", f"{name}:={_flag_text(kinds[name], value if equals else next(items, ''))}"]
        else:
            out.append(item)
    if not params:
        return out
    if "--ros-args" in out:
        at = out.index("--ros-args") + 1
        return [*out[:at], *params, *out[at:]]
    return [*out, "--ros-args", *params]


def freeze_startup_objects() -> None:
    """Collect once, then move every object alive after start-up (rclpy, torch, numpy, the node)
    into the collector's permanent generation (:func:`gc.freeze`).

    Without this, Python's cyclic collector re-scans those hundreds of thousands of objects during
    the flight: pauses of 10-85 ms (gen 1 and 2, measured in every node of a 400-decision realtime
    flight), several times the 14.75 ms deadline of a realtime step. After it, a collection scans
    only what the flight itself allocated."""
    gc.collect()
    gc.freeze()


def tear_down(node: Node, executor: Executor | None = None) -> None:
    """Release ``node``: its ``close()`` first where it has one (the recorder finalises its bag),
    then off ``executor`` (when given) and destroyed."""
    closer = getattr(node, "close", None)
    if closer is not None:
        closer()
    if executor is not None:
        executor.remove_node(node)
    node.destroy_node()


def run_node(make_node: Callable[[], Node], args: list[str] | None, refuse: Callable[[object], int]) -> int:
    """Entry point body: init, build the node, spin it until it is done or asked to stop
    (SIGINT/SIGTERM, :func:`ros_session`), clean up: the ``finally`` clauses (the recorder's bag
    finalisation among them) run on either signal.
    The node may offer ``finished() -> bool`` (stop spinning) and ``close()`` (release files).
    ``refuse(reason)`` says a refusal and returns its exit code (each node passes
    ``ds_sim.command_line.fail`` with its command's name: one line on stderr, exit 2). It answers a
    ``ROS_DOMAIN_ID`` outside 0..232 (before rclpy starts: rcl and Fast DDS would fail with a
    traceback or a port error) and a :class:`RefusedInput` from ``rclpy.init`` (a ``-p`` rcl
    cannot parse) or from the node's constructor (a parameter of the wrong type, a missing
    policy file, ...).
    """
    try:
        chosen_domain_id()
    except ValueError as exc:
        return refuse(exc)
    try:
        with ros_session(args=args):
            node = make_node()
            node.get_logger().info(f"{DISCOVERY_RANGE}={os.environ.get(DISCOVERY_RANGE)}, "
                                   f"ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID', '0')}")
            executor = make_executor()
            executor.add_node(node)
            freeze_startup_objects()
            try:
                spin_until(executor, getattr(node, "finished", lambda: False))
            finally:
                tear_down(node, executor)
    except RefusedInput as exc:  # rcl's refusal of the command line, or the node's of its input
        return refuse(exc)
    return 0
