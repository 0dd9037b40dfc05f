"""UDP endpoints: ``udp://HOST:PORT`` addresses, a sending socket, a listening socket."""

from __future__ import annotations

import contextlib
import errno
import ipaddress
import socket
import time
from typing import Any

DEFAULT_RCVBUF = 8 * 2**20


def parse_udp_url(url: str, *, listen: bool = False) -> tuple[str, int]:
    """``udp://HOST:PORT`` -> ``(host, port)``; IPv6 hosts in brackets (``udp://[::1]:5000``).

    Port 0 (the system picks one) is allowed only for listening.

    Raises
    ------
    ValueError
        With what is wrong and what was expected.
    """
    prefix = "udp://"
    if not url.startswith(prefix):
        raise ValueError(f"expected udp://HOST:PORT, got {url!r}")
    rest = url[len(prefix) :]
    if rest.startswith("["):
        host, sep, tail = rest[1:].partition("]")
        if not sep or not tail.startswith(":"):
            raise ValueError(f"expected udp://[IPV6]:PORT, got {url!r}")
        port_text = tail[1:]
    else:
        host, sep, port_text = rest.rpartition(":")
        if not sep or not host:
            raise ValueError(f"expected udp://HOST:PORT, got {url!r}")
    try:
        port = int(port_text)
    except ValueError:
        raise ValueError(f"port must be a number, got {port_text!r} in {url!r}") from None
    if not (0 if listen else 1) <= port <= 65535:
        raise ValueError(f"port {port} out of range in {url!r}")
    return host, port


def _family(host: str) -> socket.AddressFamily:
    try:
        return socket.AF_INET6 if ipaddress.ip_address(host).version == 6 else socket.AF_INET
    except ValueError:  # a name: resolve it
        infos = socket.getaddrinfo(host, None, type=socket.SOCK_DGRAM)
        return infos[0][0]


def is_loopback(host: str) -> bool:
    """Whether ``host`` names the loopback interface."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


class UdpSender:
    """A socket that sends datagrams to one address (retrying briefly when buffers are full)."""

    def __init__(self, host: str, port: int) -> None:
        self.sock = socket.socket(_family(host), socket.SOCK_DGRAM)
        self.address = (host, port)
        self.sent = 0
        self.send_errors = 0

    def send(self, data: bytes) -> None:
        """Send one datagram."""
        for attempt in range(50):
            try:
                self.sock.sendto(data, self.address)
                self.sent += 1
                return
            except OSError as exc:
                if exc.errno in (errno.ENOBUFS, errno.EAGAIN) and attempt < 49:
                    time.sleep(1e-4)
                    continue
                if exc.errno == errno.ECONNREFUSED:  # nobody listening (yet): UDP drops it
                    self.send_errors += 1
                    return
                raise

    def close(self) -> None:
        """Close the socket."""
        self.sock.close()


def open_listener(host: str, port: int, rcvbuf: int = DEFAULT_RCVBUF) -> socket.socket:
    """A non-blocking UDP socket bound to ``(host, port)`` with a large receive buffer."""
    sock = socket.socket(_family(host), socket.SOCK_DGRAM)
    with contextlib.suppress(OSError):  # the system refuses: keep its default
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
    sock.bind((host, port))
    sock.setblocking(False)
    return sock


# Datagrams kept while the receiver is not yet reading (compiling its filter).
MAX_BUFFERED_BYTES = 256 * 2**20


class EarlyBuffer:
    """Datagrams read from a listening socket by a thread, while the caller does other work.

    ``cevkf live`` listens before its filter is compiled (tens of seconds on a cold
    cache): this thread drains the socket meanwhile, so packets sent then are kept
    (with their arrival times) rather than overflowing the system's receive buffer.
    Beyond ``max_bytes`` further datagrams are counted in :attr:`dropped`. ``journal``,
    if given, gets every datagram read with its arrival time (also those dropped), so
    that what arrived while the filter compiled is on disk too.
    """

    def __init__(self, sock: socket.socket, clock: Any = time.perf_counter,
                 max_bytes: int = MAX_BUFFERED_BYTES, journal: Any = None) -> None:  # fmt: skip
        import threading

        self.sock = sock
        self.clock = clock
        self.max_bytes = max_bytes
        self.datagrams: list[tuple[bytes, float]] = []
        self.bytes = 0
        self.dropped = 0
        self.journal = journal
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="cevkf-early-buffer", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        import select

        while not self._stop.is_set():
            ready, _, _ = select.select([self.sock], [], [], 0.05)
            while ready:
                try:
                    data = self.sock.recv(65535)
                except (BlockingIOError, InterruptedError):
                    break
                except ConnectionRefusedError:
                    continue
                now = self.clock()
                if self.journal is not None:
                    self.journal(data, now)
                if self.bytes + len(data) > self.max_bytes:
                    self.dropped += 1
                    continue
                self.datagrams.append((data, now))
                self.bytes += len(data)

    def stop(self) -> list[tuple[bytes, float]]:
        """Stop reading; the datagrams kept, in their order of arrival."""
        self._stop.set()
        self._thread.join()
        out, self.datagrams = self.datagrams, []
        return out


__all__ = ["EarlyBuffer", "UdpSender", "is_loopback", "open_listener", "parse_udp_url"]
