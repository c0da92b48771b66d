"""Fixtures of the two-host tests: a real Link (skipped with one line where namespaces cannot be
made; a failure instead where ``HALFCAR_REQUIRE_NETNS=1``, as in CI) and processes inside it."""

from __future__ import annotations

import os
import queue
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from halfcar_ros.graph.dds_env import link_env
from halfcar_ros.graph.netns import Link

HERE = Path(__file__).resolve().parent
DOMAIN_ID = 7  # inside the link's own namespaces: no other participant can be there


@pytest.fixture
def link(netns: None) -> Iterator[Link]:
    made = Link.create()
    try:
        yield made
    finally:
        made.remove()


class Peer:
    """A process inside one namespace, its stdin a pipe and its stdout lines collected."""

    def __init__(self, argv: list[str], env: dict[str, str]) -> None:
        self.popen = subprocess.Popen(
            argv, env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
        )
        self.lines: queue.Queue[str] = queue.Queue()
        self.stderr: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()
        threading.Thread(target=lambda: self.stderr.extend(self.popen.stderr or []), daemon=True).start()

    def _read(self) -> None:
        assert self.popen.stdout is not None
        for line in self.popen.stdout:
            self.lines.put(line.strip())

    def send(self, line: str) -> None:
        assert self.popen.stdin is not None
        self.popen.stdin.write(line + "\n")
        self.popen.stdin.flush()

    def expect(self, prefix: str, timeout: float = 180.0) -> str:
        """The next line starting with ``prefix`` (lines before it are dropped)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                line = self.lines.get(timeout=0.1)
            except queue.Empty:
                if self.popen.poll() is not None and self.lines.empty():
                    break
                continue
            if line.startswith(prefix):
                return line
        raise AssertionError(f"no '{prefix}' line within {timeout:g} s; stderr: {''.join(self.stderr)[-1500:]}")

    def drain(self, seconds: float) -> list[str]:
        """Every line that comes within ``seconds``."""
        out: list[str] = []
        deadline = time.monotonic() + seconds
        while (left := deadline - time.monotonic()) > 0:
            try:
                out.append(self.lines.get(timeout=left))
            except queue.Empty:
                break
        return out

    def close(self) -> None:
        if self.popen.stdin is not None and not self.popen.stdin.closed:
            self.popen.stdin.close()


@pytest.fixture
def start_peer(link: Link) -> Iterator[Callable[..., Peer]]:
    """``start_peer(side, script, *args, discovery=...)``: a script of this folder inside ``side``'s
    namespace, with the two-host DDS environment (``discovery=None``: this process's environment)."""
    started: list[Peer] = []

    def start(side: str, script: str, *args: str, discovery: str | None = "subnet") -> Peer:
        env = dict(os.environ) if discovery is None else link_env(os.environ, link, side, DOMAIN_ID, discovery)
        peer = Peer(link.command(side, [sys.executable, str(HERE / script), *args]), env)
        started.append(peer)
        return peer

    yield start
    for peer in started:
        peer.close()
        try:
            peer.popen.wait(timeout=20)
        except subprocess.TimeoutExpired:
            peer.popen.kill()
            peer.popen.wait()
