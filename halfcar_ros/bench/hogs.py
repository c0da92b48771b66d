"""CPU hogs: normal-priority busy loops, one per core, that make a loaded machine on purpose.

    python -m halfcar_ros.bench.hogs N -- COMMAND ...

runs COMMAND with N hogs (``python3 -c 'while True: pass'``) beside it and stops them when it ends,
fails, or is interrupted (``make test-loaded``); its exit code is COMMAND's.  :class:`Hogs` is the
same as a context manager (``scripts/soak.py --hogs``, the tests, the bench).  Each hog is its own
session and dies with its parent (``PR_SET_PDEATHSIG``), so none outlives a killed owner.
"""

from __future__ import annotations

import contextlib
import signal
import subprocess
import sys
from types import TracebackType

from halfcar_ros.graph.processes import stop_with_parent

HOG = "while True: pass"


class Hogs:
    """``n`` busy loops at normal priority while the ``with`` block runs."""

    def __init__(self, n: int) -> None:
        if n < 0:
            raise ValueError(f"hogs: {n}; allowed: 0 or more")
        self.n = n
        self.procs: list[subprocess.Popen[bytes]] = []

    def start(self) -> None:
        for _ in range(self.n):
            self.procs.append(
                subprocess.Popen([sys.executable, "-c", HOG], start_new_session=True, preexec_fn=stop_with_parent)
            )

    def stop(self) -> None:
        for proc in self.procs:
            with contextlib.suppress(ProcessLookupError):
                proc.kill()
        for proc in self.procs:
            proc.wait()
        self.procs.clear()

    def alive(self) -> int:
        return sum(proc.poll() is None for proc in self.procs)

    def __enter__(self) -> Hogs:
        self.start()
        return self

    def __exit__(
        self, _type: type[BaseException] | None, _value: BaseException | None, _tb: TracebackType | None
    ) -> None:
        self.stop()


def main(argv: list[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if len(args) < 3 or args[1] != "--" or not args[0].isdigit():
        print("usage: python -m halfcar_ros.bench.hogs N -- COMMAND ...", file=sys.stderr)
        return 2
    with Hogs(int(args[0])) as hogs:
        pids = " ".join(str(p.pid) for p in hogs.procs)
        print(f"[hogs] {hogs.n} busy loops at normal priority (pids {pids}) beside: {' '.join(args[2:])}", flush=True)
        child = subprocess.Popen(args[2:])
        try:
            return child.wait()
        except KeyboardInterrupt:
            child.send_signal(signal.SIGINT)
            return child.wait()


if __name__ == "__main__":
    raise SystemExit(main())
