"""A raw protocol connection to the event server, for the bad-input tests of test_acquisition_server.py and
test_hygiene_acquisition.py (one copy)."""

import socket

TOKEN = "t0ken-for-tests"


class Raw:
    """A raw protocol connection (for bad-input tests)."""

    def __init__(self, port, timeout=5.0):
        self.s = socket.create_connection(("127.0.0.1", port), timeout=timeout)
        self.f = self.s.makefile("rb")

    def send(self, data: bytes):
        self.s.sendall(data)

    def line(self) -> bytes:
        """The next line; b"" once the server has closed (EOF or reset)."""
        try:
            return self.f.readline()
        except ConnectionResetError:
            return b""

    def hello(self, token=TOKEN, cid="raw"):
        self.send(f"HELLO {cid} {token}\n".encode())
        return self.line()

    def close(self):
        self.s.close()
