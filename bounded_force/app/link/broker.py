"""A loopback hub for LCM's tcpq:// provider: the transport of the robot link (docs/link.md).

Drake's DrakeLcm takes `tcpq://127.0.0.1:PORT`: every process connects to one hub, which
relays each published message to the connections subscribed to its channel. This is LCM's
own tcpq protocol (lcm/lcm_tcpq.c; its Java hub is lcm.lcm.TCPService), so the link carries
the same encoded lcmt_* messages as a real network would, with no multicast:

    client -> hub:  MAGIC_CLIENT, VERSION, then frames (uint32 big-endian throughout):
                    PUBLISH (1), channel length, channel, data length, data
                    SUBSCRIBE (2) or UNSUBSCRIBE (3), channel length, channel (a regex)
    hub -> client:  MAGIC_SERVER, VERSION, then PUBLISH frames of the subscribed channels

It binds 127.0.0.1 only. A malformed frame closes that one connection and is counted; the
others go on. Run it as `python -m bounded_force.app.link.broker`: it prints its port.
"""

from __future__ import annotations

import re
import socket
import struct
import sys
import threading

MAGIC_SERVER, MAGIC_CLIENT, VERSION = 0x287617FA, 0x287617FB, 0x0100
PUBLISH, SUBSCRIBE, UNSUBSCRIBE = 1, 2, 3
MAX_CHANNEL = 256  # bytes; LCM's own limit is 63
MAX_MESSAGE = 1 << 20  # bytes: a status of 7 joints is about 600


class Broker:
    """The hub, serving in threads of this process (start(); stop())."""

    def __init__(self, port: int = 0):
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._sock.bind(("127.0.0.1", port))
        self._sock.listen(16)
        self.port = self._sock.getsockname()[1]
        self._subs: dict[socket.socket, list] = {}
        self._lock = threading.Lock()
        self.malformed = 0  # connections closed for a malformed frame
        self.relayed = 0

    @property
    def url(self) -> str:
        return f"tcpq://127.0.0.1:{self.port}"

    def start(self) -> "Broker":
        threading.Thread(target=self._accept, daemon=True).start()
        return self

    def stop(self) -> None:
        self._sock.close()
        with self._lock:
            for conn in list(self._subs):
                conn.close()
            self._subs.clear()

    def _accept(self) -> None:
        while True:
            try:
                conn, _ = self._sock.accept()
            except OSError:
                return
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            threading.Thread(target=self._serve, args=(conn,), daemon=True).start()

    def _serve(self, conn: socket.socket) -> None:
        try:
            magic, _ = struct.unpack(">II", _recv(conn, 8))
            if magic != MAGIC_CLIENT:
                raise ValueError("not an LCM tcpq client")
            conn.sendall(struct.pack(">II", MAGIC_SERVER, VERSION))
            with self._lock:
                self._subs[conn] = []
            while True:
                kind, size = struct.unpack(">II", _recv(conn, 8))
                if kind not in (PUBLISH, SUBSCRIBE, UNSUBSCRIBE) or size > MAX_CHANNEL:
                    raise ValueError(f"frame type {kind}, channel of {size} bytes")
                channel = _recv(conn, size).decode("utf-8")
                if kind == PUBLISH:
                    (length,) = struct.unpack(">I", _recv(conn, 4))
                    if length > MAX_MESSAGE:
                        raise ValueError(f"a message of {length} bytes")
                    self._relay(channel, struct.pack(">II", PUBLISH, size) + channel.encode() +
                                struct.pack(">I", length) + _recv(conn, length))
                else:
                    pattern = re.compile(channel)
                    with self._lock:
                        if kind == SUBSCRIBE:
                            self._subs[conn].append(pattern)
                        else:
                            self._subs[conn] = [p for p in self._subs[conn] if p.pattern != channel]
        except (ConnectionError, OSError):
            pass
        except (ValueError, UnicodeDecodeError, re.error, struct.error):
            self.malformed += 1
        finally:
            with self._lock:
                self._subs.pop(conn, None)
            conn.close()

    def _relay(self, channel: str, frame: bytes) -> None:
        with self._lock:
            targets = [c for c, patterns in self._subs.items() if any(p.fullmatch(channel) for p in patterns)]
        for conn in targets:
            try:
                conn.sendall(frame)
                self.relayed += 1
            except OSError:
                pass


QUICKACK = getattr(socket, "TCP_QUICKACK", None)  # Linux


def _recv(conn: socket.socket, size: int) -> bytes:
    """size bytes, ACKed at once: LCM's tcpq clients leave Nagle on, and a delayed ACK (40 ms on
    Linux) would hold each small message that follows another (TCP_QUICKACK, re-armed per read)."""
    data = bytearray()
    while len(data) < size:
        chunk = conn.recv(size - len(data))
        if not chunk:
            raise ConnectionError("closed")
        if QUICKACK is not None:
            conn.setsockopt(socket.IPPROTO_TCP, QUICKACK, 1)
        data += chunk
    return bytes(data)


def main() -> int:
    """Serves until stdin closes (the parent's end of a pipe) or a signal: prints the port."""
    broker = Broker().start()
    print(broker.port, flush=True)
    try:
        sys.stdin.read()
    except KeyboardInterrupt:
        pass
    broker.stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())
