"""Plain UDP datagrams across a Link, for the tests of its rules (no DDS in the way).

python udp_peer.py recv ADDRESS PORT   # prints "ready"; counts datagrams until 1 s passes
                                       # without one (30 s before the first) -> "received N BYTES"
python udp_peer.py send ADDRESS PORT COUNT SIZE
"""

from __future__ import annotations

import socket
import sys

SO_RCVBUFFORCE = 33  # Linux: SO_RCVBUF above net.core.rmem_max (needs CAP_NET_ADMIN)


def main() -> None:
    mode, address, port = sys.argv[1], sys.argv[2], int(sys.argv[3])
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    if mode == "send":
        count, size = int(sys.argv[4]), int(sys.argv[5])
        for _ in range(count):
            sock.sendto(b"x" * size, (address, port))
        return
    sock.setsockopt(socket.SOL_SOCKET, SO_RCVBUFFORCE, 16 << 20)  # root: no drops in the socket's buffer
    sock.bind((address, port))
    print("ready", flush=True)
    count = total = 0
    sock.settimeout(30.0)
    while True:
        try:
            total += len(sock.recv(65536))
        except TimeoutError:
            break
        count += 1
        sock.settimeout(1.0)
    print(f"received {count} {total}", flush=True)


if __name__ == "__main__":
    main()
