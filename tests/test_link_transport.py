"""The robot link's transport (issue 30, item 6; docs/link.md): LCM's tcpq protocol through the
project's loopback hub, between processes, carrying Drake's encoded lcmt_* messages."""

import socket
import struct
import subprocess
import sys
import time

import numpy as np
import pytest
from drake import lcmt_panda_status
from pydrake.lcm import DrakeLcm


@pytest.fixture
def hub():
    """The hub in its own process (a DrakeLcm call holds the GIL: a hub in this process would
    wait for it); it stops when its stdin closes."""
    proc = subprocess.Popen([sys.executable, "-m", "bounded_force.app.link.broker"], stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, text=True)
    port = int(proc.stdout.readline())
    yield port
    proc.stdin.close()
    proc.wait(timeout=10)


def _status(n: int, t_us: int) -> lcmt_panda_status:
    msg = lcmt_panda_status()
    msg.utime = t_us
    msg.num_joints = n
    msg.joint_position = np.linspace(-1.0, 1.0, n).tolist()
    msg.joint_velocity = [0.0] * n
    for name in ("joint_position_desired", "joint_velocity_desired", "joint_acceleration_desired",
                 "joint_torque", "joint_torque_desired", "joint_torque_external"):
        setattr(msg, name, [0.0] * n)
    return msg


def _receive(lcm, got, count, timeout=5.0):
    end = time.monotonic() + timeout
    while len(got) < count and time.monotonic() < end:
        lcm.HandleSubscriptions(10)


def test_a_status_crosses_the_hub_between_drake_lcm_clients(hub):
    url = f"tcpq://127.0.0.1:{hub}"
    sender, receiver = DrakeLcm(url), DrakeLcm(url)
    got = []
    receiver.Subscribe("BF_A_PANDA_STATUS", got.append)
    time.sleep(0.1)  # the subscription reaches the hub before the first publish
    sent = _status(7, 1234)
    sender.Publish("BF_A_PANDA_STATUS", sent.encode(), None)
    _receive(receiver, got, 1)
    assert len(got) == 1
    back = lcmt_panda_status.decode(got[0])
    assert back.utime == 1234 and list(back.joint_position) == list(sent.joint_position)


def test_two_channel_sets_never_cross_and_garbage_breaks_nothing(hub):
    """A client of run A hears none of run B's messages; a connection that sends garbage is
    closed by the hub, and the others go on."""
    url = f"tcpq://127.0.0.1:{hub}"
    a, b, sender = DrakeLcm(url), DrakeLcm(url), DrakeLcm(url)
    got_a, got_b = [], []
    a.Subscribe("BF_A_PANDA_STATUS", got_a.append)
    b.Subscribe("BF_B_PANDA_STATUS", got_b.append)
    with socket.create_connection(("127.0.0.1", hub)) as rogue:
        rogue.sendall(b"GET / HTTP/1.1\r\n\r\n")  # not the tcpq handshake
        assert _closed(rogue)
    with socket.create_connection(("127.0.0.1", hub)) as rogue:  # a valid handshake, then a bad frame
        rogue.sendall(struct.pack(">II", 0x287617FB, 0x0100))
        assert struct.unpack(">I", rogue.recv(8)[:4])[0] == 0x287617FA
        rogue.sendall(struct.pack(">II", 9, 4) + b"junk")
        assert _closed(rogue)
    time.sleep(0.1)
    for k in range(5):
        sender.Publish("BF_A_PANDA_STATUS", _status(7, k).encode(), None)
        sender.Publish("BF_B_PANDA_STATUS", _status(6, 100 + k).encode(), None)
    _receive(a, got_a, 5)
    _receive(b, got_b, 5)
    assert [lcmt_panda_status.decode(m).utime for m in got_a] == [0, 1, 2, 3, 4]
    assert [lcmt_panda_status.decode(m).utime for m in got_b] == [100, 101, 102, 103, 104]


def _closed(sock) -> bool:
    """Whether the hub closed this connection (an orderly close, or a reset where it left bytes unread)."""
    sock.settimeout(5)
    try:
        return sock.recv(16) == b""
    except ConnectionResetError:
        return True


def test_the_hub_listens_on_loopback_only():
    from bounded_force.app.link.broker import Broker

    broker = Broker().start()
    try:
        assert broker._sock.getsockname()[0] == "127.0.0.1" and broker.url.startswith("tcpq://127.0.0.1:")
    finally:
        broker.stop()
