"""Process lifecycle of the nodes: signals, spinning, an orderly shutdown.

* :class:`StopFlag` -- SIGINT/SIGTERM set a flag the main loop polls (nothing raised or shut
  down inside a signal handler);
* :func:`spin_until_stopped` -- spin an executor until the flag is set or the context goes down;
* :func:`drain` -- after the stop, run what is still queued (nothing recorded is lost);
* :func:`stop_node_threads` -- stop a node's own threads (the sim loop) before any node is
  destroyed;
* :func:`node_executor` -- the executor of a single-node process (EventsExecutor);
* :func:`spin_node_main` -- ``main()`` of a single-node process;
* :class:`BackgroundSpin` -- spin an executor in a daemon thread (the observer node).
"""

from __future__ import annotations

import signal
import sys
import threading
from collections.abc import Callable, Iterable
from types import FrameType
from typing import Any

import rclpy
from rclpy.context import Context
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from gauge_ros.errors import GaugeRosError
from gauge_ros.rosenv import ensure_local_discovery


class StopFlag:
    """SIGINT/SIGTERM -> a flag the main loop polls; nothing is raised or shut down inside a
    signal handler.  (rclpy's own handler shuts the context down from its signal thread while
    the executor may be inside ``take_message``: that race gave ``RuntimeError: Unable to
    convert call argument '0' to Python object`` tracebacks at shutdown.)  A second signal
    while stopping restores the default action, so a third Ctrl-C kills."""

    def __init__(self) -> None:
        self.event = threading.Event()
        self._old: dict[int, Any] = {}
        self._count = 0
        for sig in (signal.SIGINT, signal.SIGTERM):
            self._old[sig] = signal.signal(sig, self._on_signal)

    def _on_signal(self, signum: int, frame: FrameType | None) -> None:
        self._count += 1
        self.event.set()
        if self._count >= 2:
            signal.signal(signum, signal.SIG_DFL)

    def is_set(self) -> bool:
        """A stop was requested."""
        return self.event.is_set()

    def set(self) -> None:
        """Request the stop (as a signal does)."""
        self.event.set()

    def restore(self) -> None:
        """Put the previous SIGINT/SIGTERM handlers back."""
        for sig, h in self._old.items():
            try:
                signal.signal(sig, h)
            except (TypeError, ValueError):
                pass
        self._old = {}


class BackgroundSpin:
    """Spin ``executor`` in a daemon thread until :meth:`stop` (test probes, the demo's client).

    Errors raised while the context goes down end the thread quietly."""

    def __init__(self, executor: Executor, timeout_sec: float = 0.05) -> None:
        self.executor = executor
        self._timeout = timeout_sec
        self._stop = False
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        while not self._stop:
            try:
                self.executor.spin_once(timeout_sec=self._timeout)
            except Exception:
                return

    def stop(self, join_timeout: float = 2.0) -> None:
        """End the spin loop and join the thread (at most ``join_timeout`` s)."""
        self._stop = True
        self.thread.join(join_timeout)


def stop_node_threads(nodes: Iterable[Node]) -> None:
    """Call ``node.stop()`` where a node has one (its own threads, e.g. the sim loop), so they end
    before any node is destroyed; errors there never block the shutdown."""
    for node in nodes:
        st = getattr(node, 'stop', None)
        if callable(st):
            try:
                st()
            except Exception:
                pass


def drain(
    executor: Executor, window_sec: float = 0.1, quiet_events: int = 3, budget_sec: float = 10.0
) -> int:
    """Run what is still queued after a stop, so nothing that arrived is lost (the logger's
    backlog: a composed process that fell behind real time still holds seconds of samples in
    its subscriptions' queues when the stop comes).

    Spins ``executor`` in windows of ``window_sec`` until, in a window, ``spin_once`` found
    work at most ``quiet_events`` times (timers alone: the queues are empty) or ``budget_sec``
    is spent.  (EventsExecutor may run a whole queue in one ``spin_once``.)  Errors while the
    context goes down end it quietly.

    Returns:
        The number of ``spin_once`` calls that found work.
    """
    import time  # noqa: PLC0415 - only at shutdown

    done = 0
    end = time.monotonic() + budget_sec
    while time.monotonic() < end:
        events = 0
        window_end = time.monotonic() + window_sec
        while (now := time.monotonic()) < window_end:
            try:
                executor.spin_once(timeout_sec=window_end - now)
            except Exception:
                return done
            if time.monotonic() < window_end:
                events += 1
        done += events
        if events <= quiet_events:
            break
    return done


def spin_until_stopped(executor: Executor, stop: StopFlag, timeout_sec: float = 0.1) -> None:
    """Spin ``executor`` until ``stop`` is set or the context goes down.  Exceptions raised by a
    take/publish after the stop was requested (the shutdown race) are swallowed; others
    propagate."""
    while not stop.is_set():
        try:
            executor.spin_once(timeout_sec=timeout_sec)
        except (KeyboardInterrupt, ExternalShutdownException):
            return
        except Exception:
            if stop.is_set() or not rclpy.ok():
                return
            raise


def node_executor(context: Context | None = None) -> Executor:
    """The executor of a single-node process: rclpy's EventsExecutor (``rclpy.experimental``),
    as the composed launcher uses; SingleThreadedExecutor where this rclpy has none.

    SingleThreadedExecutor rebuilds its wait set (every subscription, timer, service and QoS
    event handler of the node) for every callback it runs: ~150 us of the 1 kHz path, against
    ~10 us for EventsExecutor."""
    kw: dict[str, Any] = {} if context is None else {'context': context}
    try:
        from rclpy.experimental import EventsExecutor  # noqa: PLC0415 - optional in rclpy
    except ImportError:
        return SingleThreadedExecutor(**kw)
    return EventsExecutor(**kw)


def spin_node_main(
    node_factory: Callable[[], Node], args: list[str] | None = None, name: str = 'gauge_ros node'
) -> int:
    """``main()`` of a node module: LOCALHOST discovery, init, spin until Ctrl-C/SIGTERM, exit.

    The signal only sets a flag (:class:`StopFlag`); the main thread then leaves the spin loop,
    stops the node's threads, destroys the node and shuts rclpy down, in that order."""
    ensure_local_discovery(announce=lambda s: print(s, file=sys.stderr, flush=True))  # noqa: T201 - the launcher's output on stderr
    stop = StopFlag()
    rclpy.init(
        args=args if args is not None else sys.argv, signal_handler_options=SignalHandlerOptions.NO
    )
    node = None
    executor = None
    rc = 0
    try:
        node = node_factory()
        executor = node_executor()
        executor.add_node(node)
        spin_until_stopped(executor, stop)
    except GaugeRosError as exc:
        print(f'{name}: error: {exc}', file=sys.stderr)  # noqa: T201 - the launcher's output on stderr
        rc = 1
    except KeyboardInterrupt:
        pass
    finally:
        stop.set()
        if node is not None:
            stop_node_threads([node])
            if executor is not None and rc == 0:
                drain(executor)
            try:
                if executor is not None:
                    executor.remove_node(node)
            except Exception:
                pass
            try:
                node.destroy_node()
            except Exception:
                pass
        if executor is not None:
            try:
                executor.shutdown(timeout_sec=1.0)
            except Exception:
                pass
        rclpy.try_shutdown()
        stop.restore()
    return rc
