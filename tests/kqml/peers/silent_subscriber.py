"""A KQML subscriber that never reads: it subscribes, says so on stdout, then waits for its stdin to close.

Usage: silent_subscriber.py PORT PATTERN. Its receive buffer is small, so the facilitator's
unsent bytes pile up on the facilitator's side.
"""

import socket
import sys


def main():
    port, pattern = int(sys.argv[1]), sys.argv[2]
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    sock.connect(("127.0.0.1", port))
    sock.sendall(f"(subscribe :reply-with silent :content (ask-one :content {pattern}))\n".encode())
    print('{"subscribed": true}', flush=True)
    sys.stdin.read()
    sock.close()


if __name__ == "__main__":
    main()
