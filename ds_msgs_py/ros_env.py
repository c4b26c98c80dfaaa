"""Keep DDS on loopback unless asked otherwise: call :func:`configure_ros_environment` before
importing rclpy.

Fast DDS discovery multicasts on every interface by default. Every entry point, test and
script of this project sets ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` (unless the user set it
deliberately) before rclpy is imported or initialised. ``ROS_LOCALHOST_ONLY`` is deprecated and
overrides the range, so it is never set here.
"""

from __future__ import annotations

import os
import random
import socket
import sys
import warnings

DISCOVERY_RANGE = "ROS_AUTOMATIC_DISCOVERY_RANGE"
DOMAIN_ID = "ROS_DOMAIN_ID"
MAX_DOMAIN_ID = 232  # the largest domain whose RTPS ports fit in 16 bits
REFUSED = 2  # exit status of refused input: the project's CANNOT_RUN (ds_sim/command_line.py), which this layer cannot import


def domain_in_use(domain: int) -> bool:
    """Whether a DDS participant on this host holds ``domain``'s first metatraffic unicast port
    (RTPS port mapping: 7400 + 250 domain + 10, bound by the domain's first participant)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        try:
            probe.bind(("0.0.0.0", 7410 + 250 * domain))
        except OSError:
            return True
    return False


def chosen_domain_id() -> int | None:
    """``ROS_DOMAIN_ID`` when the user set it (None when unset or empty); ``ValueError`` unless it
    is an integer in 0..232: rcl refuses what is not a number, and Fast DDS cannot map a larger
    domain to RTPS ports (7400 + 250 domain + 11 must fit in 16 bits: "Calculated port number is
    too high")."""
    text = os.environ.get(DOMAIN_ID, "").strip()
    if not text:
        return None
    if not text.isdigit() or int(text) > MAX_DOMAIN_ID:
        raise ValueError(f"{DOMAIN_ID}={os.environ[DOMAIN_ID]!r} is not a ROS domain: give an integer in "
                         f"0..{MAX_DOMAIN_ID} (Fast DDS maps larger ones to ports beyond 65535), or unset it")
    return int(text)


def run_domain_id() -> tuple[int, bool]:
    """The ROS domain of one run of the stack, and whether the user chose it: ``ROS_DOMAIN_ID``
    when set (:func:`chosen_domain_id`, which refuses one outside 0..232), else a random domain
    in 0..232 that no participant on this host uses, so that a run never hears another run's
    nodes (two runs that draw at the same instant may still meet: 1 in 233)."""
    chosen = chosen_domain_id()
    if chosen is not None:
        return chosen, True
    draw = random.SystemRandom()
    candidates = draw.sample(range(MAX_DOMAIN_ID + 1), 64)
    return next((d for d in candidates if not domain_in_use(d)), candidates[0]), False


STATIC_PEERS = "ROS_STATIC_PEERS"
DISCOVERY_CHOICES = {"localhost": "LOCALHOST", "subnet": "SUBNET", "system_default": "SYSTEM_DEFAULT", "off": "OFF"}


def network_opt_in(argv: list[str]) -> tuple[dict[str, str], list[str]]:
    """The environment that ``--discovery RANGE`` and ``--peers HOST[,HOST]`` in ``argv`` ask for
    (``ROS_AUTOMATIC_DISCOVERY_RANGE``, ``ROS_STATIC_PEERS``), and ``argv`` without them. The
    explicit opt-in to leave loopback (hardware in the loop across computers). Raises
    ``ValueError`` for a range it does not know or ``--peers`` without a host."""
    wanted: dict[str, str] = {}
    rest: list[str] = []
    items = iter(argv)
    for item in items:
        flag, _, value = item.partition("=")
        if flag not in ("--discovery", "--peers"):
            rest.append(item)
            continue
        value = value or next(items, "")
        if flag == "--discovery":
            if value not in DISCOVERY_CHOICES:
                raise ValueError(f"--discovery must be one of {sorted(DISCOVERY_CHOICES)}, got {value!r}")
            wanted[DISCOVERY_RANGE] = DISCOVERY_CHOICES[value]
        else:
            peers = [p.strip() for p in value.split(",") if p.strip()]
            if not peers:
                raise ValueError("--peers needs HOST[,HOST...]")
            wanted[STATIC_PEERS] = ";".join(peers)
    return wanted, rest


def checked_network_opt_in(argv: list[str]) -> tuple[dict[str, str], list[str]]:
    """:func:`network_opt_in`, or the end of the process where its flags are bad: one line naming
    the program on stderr, exit status 2 (``REFUSED``), before anything starts."""
    try:
        return network_opt_in(argv)
    except ValueError as error:
        print(f"{os.path.basename(sys.argv[0]) or 'python'}: {error}", file=sys.stderr, flush=True)
        raise SystemExit(REFUSED) from None


def configure_ros_environment(argv: list[str] | None = None) -> None:
    """Set the discovery range (loopback unless the user set ``ROS_AUTOMATIC_DISCOVERY_RANGE``
    or the command line opts in with ``--discovery``/``--peers``, see :func:`network_opt_in`)
    and the ament prefix the pip wheels leave unset. Runs when ``ds_msgs_py`` is imported, which
    every entry point does before rclpy loads. A bad ``--discovery`` or ``--peers`` ends the
    process there with one line naming the program and exit status 2, before anything starts."""
    wanted, _ = checked_network_opt_in(sys.argv[1:] if argv is None else argv)
    os.environ.update(wanted)
    os.environ.setdefault(DISCOVERY_RANGE, "LOCALHOST")
    os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)
    if os.environ.get("ROS_LOCALHOST_ONLY"):
        warnings.warn(
            "ROS_LOCALHOST_ONLY is set: it is deprecated and overrides ROS_AUTOMATIC_DISCOVERY_RANGE",
            stacklevel=2,
        )


configure_ros_environment()
