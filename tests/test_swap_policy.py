"""scripts/swap_policy.py against a real policy node process: accepted, refused with the node's
reason, no node at all, and a Ctrl-C while waiting."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from ds_policy.stand_in import export_stand_in
from ros_helpers import stop_process

pytestmark = pytest.mark.slow  # real node processes (the quick tier: -m "not slow")

REPO = Path(__file__).resolve().parents[1]
SCRIPT = REPO / "scripts" / "swap_policy.py"


def swap(*args: str, timeout: float = 120.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(SCRIPT), *args], capture_output=True, text=True, timeout=timeout,
                          env=os.environ.copy())


NODE = "ds_policy_swap_test"  # a name of its own: a default-named policy node another test leaves shutting down
# in the same domain answers the default name's services too, and would take (or refuse) the swap


@pytest.fixture()
def policy_node(tmp_path):
    first = export_stand_in(tmp_path / "first.pt", bank_deg=10.0)
    proc = subprocess.Popen([sys.executable, "-m", "ds_policy.policy_node", "--ros-args", "-r", f"__node:={NODE}",
                             "-p", f"policy:={first}"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=os.environ.copy())
    try:
        yield proc
    finally:
        stop_process(proc)


def test_swap_accepted_and_refused_with_the_nodes_reason(policy_node, tmp_path):
    second = export_stand_in(tmp_path / "second.pt", bank_deg=-10.0)
    accepted = swap(str(second), "--node", NODE, "--timeout", "60")
    assert accepted.returncode == 0, accepted.stderr
    assert "accepted" in accepted.stdout and "second.pt" in accepted.stdout
    corrupt = tmp_path / "corrupt.pt"
    corrupt.write_bytes(b"not a policy")
    refused = swap(str(corrupt), "--node", NODE, "--timeout", "60")
    assert refused.returncode == 1
    assert refused.stderr.startswith("refused: ") and "not a TorchScript policy file" in refused.stderr


def test_no_policy_node_is_exit_2():
    result = swap("default", "--node", "ds_policy_that_is_not_running", "--timeout", "2", timeout=60)
    assert result.returncode == 2 and "no node" in result.stderr


def test_ctrl_c_while_waiting_for_the_node_is_exit_130():
    proc = subprocess.Popen([sys.executable, str(SCRIPT), "default", "--node", "ds_policy_that_is_not_running",
                             "--timeout", "120"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=os.environ.copy())
    try:
        assert proc.stdout.readline().startswith("waiting up to 120 s"), proc.stderr.read()
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=30) == 130
        assert proc.stderr.read().strip() == "interrupted"
    finally:
        stop_process(proc)
