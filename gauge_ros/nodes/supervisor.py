"""A small process supervisor for ``gauge-ros launch --processes`` (ros2 launch is not installable).

Each child is one node process (``python -m gauge_ros.nodes.<module> --ros-args ...`` with this
venv's interpreter, so the ROS wheels bootstrap).  The supervisor

* prefixes every output line of a child with ``[name]``;
* forwards SIGINT/SIGTERM to all children (children run in their own process group, so a
  terminal Ctrl-C reaches them once, through the supervisor), waits ``grace`` seconds, then
  kills what is left;
* reports a child that dies (exit code or signal) and, when asked (``respawn``), starts it
  again after ``respawn_delay`` seconds, at most ``max_restarts`` times per child;
* exits when all children are gone: 0 after a clean shutdown, 1 if a child failed.

Children get ``PR_SET_PDEATHSIG`` (SIGTERM) so they never outlive a killed supervisor.
"""

from __future__ import annotations

import ctypes
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from types import FrameType
from typing import Any


@dataclass
class ChildSpec:
    """One child process: its name, command line, environment (None: ours) and respawn."""

    name: str
    argv: list[str]
    env: dict[str, str] | None = None
    respawn: bool = False


@dataclass
class _Child:
    spec: ChildSpec
    proc: subprocess.Popen | None = None
    restarts: int = 0
    next_start: float = 0.0
    exit_codes: list[int] = field(default_factory=list)
    reader: threading.Thread | None = None


def _pdeathsig() -> None:  # runs in the child between fork and exec
    try:
        libc = ctypes.CDLL('libc.so.6', use_errno=True)
        libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except Exception:
        pass


def describe_exit(code: int) -> str:
    """'exited with code N' or 'killed by signal NAME' for a Popen return code."""
    if code < 0:
        try:
            return f'killed by signal {signal.Signals(-code).name}'
        except ValueError:
            return f'killed by signal {-code}'
    return f'exited with code {code}'


class Supervisor:
    """Start, watch, restart and stop a set of child processes (see module docstring)."""

    def __init__(
        self,
        specs: Sequence[ChildSpec],
        respawn: bool = False,
        respawn_delay: float = 1.0,
        max_restarts: int = 5,
        grace: float = 10.0,
        log: Callable[[str], None] | None = None,
        prefix_output: bool = True,
    ) -> None:
        self.children = [_Child(spec=s) for s in specs]
        self.respawn = respawn
        self.respawn_delay = respawn_delay
        self.max_restarts = max_restarts
        self.grace = grace
        self.prefix_output = prefix_output
        self._log = log or (lambda s: print(s, file=sys.stderr, flush=True))  # noqa: T201 - the launcher's output on stderr
        self._stop = threading.Event()
        self._stop_signal: int = signal.SIGINT
        self._lock = threading.Lock()
        self.events: list[str] = []  # what happened, for tests and the final summary

    def log(self, text: str) -> None:
        """Record ``text`` in :attr:`events` and print it as ``[supervisor] text``."""
        self.events.append(text)
        self._log(f'[supervisor] {text}')

    # children --------------------------------------------------------------------------------
    def _start(self, child: _Child) -> None:
        spec = child.spec
        env = dict(os.environ if spec.env is None else spec.env)
        env.setdefault('PYTHONUNBUFFERED', '1')
        pipe = subprocess.PIPE if self.prefix_output else None
        child.proc = subprocess.Popen(
            spec.argv,
            env=env,
            stdout=pipe,
            stderr=subprocess.STDOUT if self.prefix_output else None,
            stdin=subprocess.DEVNULL,
            process_group=0,
            preexec_fn=_pdeathsig,
            text=True,
            errors='replace',
            bufsize=1,
        )
        self.log(f'started {spec.name} (pid {child.proc.pid})')
        if self.prefix_output:
            child.reader = threading.Thread(
                target=self._pump, args=(spec.name, child.proc), daemon=True
            )
            child.reader.start()

    @staticmethod
    def _pump(name: str, proc: subprocess.Popen) -> None:
        assert proc.stdout is not None  # started with stdout=PIPE
        for line in proc.stdout:
            sys.stdout.write(f'[{name}] {line}' if line.endswith('\n') else f'[{name}] {line}\n')
            sys.stdout.flush()

    def pid(self, name: str) -> int | None:
        """The pid of child ``name`` while it runs, else None."""
        for c in self.children:
            if c.spec.name == name and c.proc is not None and c.proc.poll() is None:
                return c.proc.pid
        return None

    def restart(self, name: str) -> None:
        """Stop child ``name`` (SIGINT) and start it again now."""
        for c in self.children:
            if c.spec.name == name:
                if c.proc is not None and c.proc.poll() is None:
                    self._signal(c.proc, signal.SIGINT)
                    try:
                        c.proc.wait(self.grace)
                    except subprocess.TimeoutExpired:
                        c.proc.kill()
                        c.proc.wait()
                self._start(c)
                return
        raise KeyError(name)

    @staticmethod
    def _signal(proc: subprocess.Popen, sig: int) -> None:
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            pass
        except PermissionError:  # pragma: no cover
            proc.send_signal(sig)

    # main loop -------------------------------------------------------------------------------
    def request_stop(self, sig: int = signal.SIGINT) -> None:
        """Stop the children with ``sig`` (the main loop forwards it; SIGINT by default)."""
        self._stop_signal = sig
        self._stop.set()

    def _on_signal(self, signum: int, frame: FrameType | None) -> None:
        if self._stop.is_set():  # second Ctrl-C: kill now
            for c in self.children:
                if c.proc is not None and c.proc.poll() is None:
                    self._signal(c.proc, signal.SIGKILL)
            return
        self.request_stop(signum)

    def run(self, install_signal_handlers: bool = True, poll: float = 0.1) -> int:
        """Start every child, restart those that exit (``respawn``), stop on a signal.

        Returns 0 when every child ended cleanly, else 1.
        """
        old: dict[int, Any] = {}
        if install_signal_handlers and threading.current_thread() is threading.main_thread():
            old = {s: signal.signal(s, self._on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
        failed = False
        try:
            for c in self.children:
                self._start(c)
            while not self._stop.is_set():
                alive = 0
                now = time.monotonic()
                for c in self.children:
                    if c.proc is None:
                        if c.next_start and now >= c.next_start:
                            c.next_start = 0.0
                            self._start(c)
                            alive += 1
                        elif c.next_start:
                            alive += 1
                        continue
                    code = c.proc.poll()
                    if code is None:
                        alive += 1
                        continue
                    c.exit_codes.append(code)
                    c.proc = None
                    if c.reader is not None:
                        c.reader.join(1.0)
                    self.log(f'child {c.spec.name} {describe_exit(code)}')
                    if code != 0:
                        failed = True
                    if (self.respawn or c.spec.respawn) and c.restarts < self.max_restarts:
                        c.restarts += 1
                        c.next_start = now + self.respawn_delay
                        self.log(
                            f'restarting {c.spec.name} in {self.respawn_delay:g} s '
                            f'(restart {c.restarts} of at most {self.max_restarts})'
                        )
                        alive += 1
                    elif self.respawn or c.spec.respawn:
                        self.log(f'{c.spec.name}: restart limit reached, not restarting')
                if alive == 0:
                    self.log('all children have exited')
                    return 1 if failed else 0
                self._stop.wait(poll)
            return self.shutdown() or (1 if failed else 0)
        finally:
            if not self._stop.is_set():
                self.shutdown()
            for s, h in old.items():
                signal.signal(s, h)

    def shutdown(self) -> int:
        """Forward the stop signal to every child, wait ``grace`` s, kill the rest.

        Returns 0 when every child stopped cleanly."""
        sig = self._stop_signal
        running = [c for c in self.children if c.proc is not None and c.proc.poll() is None]
        if running:
            name = signal.Signals(sig).name if isinstance(sig, int) else str(sig)
            self.log(f'forwarding {name} to {", ".join(c.spec.name for c in running)}')
        procs = [(c, c.proc) for c in running if c.proc is not None]
        for _c, proc in procs:
            self._signal(proc, sig)
        deadline = time.monotonic() + self.grace
        rc = 0
        for c, proc in procs:
            try:
                code = proc.wait(max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                self.log(f'{c.spec.name} did not stop within {self.grace:g} s: killing it')
                self._signal(proc, signal.SIGKILL)
                code = proc.wait()
                rc = 1
            c.exit_codes.append(code)
            if code not in (0, -signal.SIGINT, -signal.SIGTERM, 130, 143):
                self.log(f'child {c.spec.name} {describe_exit(code)} during shutdown')
                rc = 1
            if c.reader is not None:
                c.reader.join(1.0)
            c.proc = None
        self._stop.set()
        if running:
            self.log('all children stopped' + ('' if rc == 0 else ' (not all cleanly)'))
        return rc
