"""Launch plans: which nodes run, with which parameters, composed in one process or one each.

``ros2 launch`` is not installable from wheels, so gauge_ros launches itself:

* a :class:`LaunchPlan` lists the nodes (name, module, class), the ROS 2 parameter YAML files
  (``<node>: ros__parameters:`` and ``/**``) and per-node overrides;
* :func:`run_composed` builds every node in this process and spins them on one executor;
* :func:`run_processes` starts each node as ``python -m gauge_ros.nodes.<module> --ros-args
  --params-file ...`` (this venv's interpreter) under
  :class:`~gauge_ros.nodes.supervisor.Supervisor`.

Both modes pass the same files in the same order (the overrides last, as a generated YAML), so
a node sees the same parameters either way.  In a namespace the files' node sections
(``sim:``, ``gauge:``) are passed as copies keyed ``/<namespace>/<node>``
(:func:`namespaced_params_file`): rcl applies a plain ``sim:`` key to ``/sim`` only.  The
planner and logger nodes are optional: when their module is not importable the plan skips them
with a log line.
"""

from __future__ import annotations

import importlib
import importlib.util
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import yaml

from gauge_ros.errors import GaugeRosError
from gauge_ros.nodes.launch_table import NODES
from gauge_ros.nodes.supervisor import ChildSpec, Supervisor, _pdeathsig

if TYPE_CHECKING:
    from rclpy.context import Context
    from rclpy.executors import Executor
    from rclpy.node import Node

#: node key -> (module, class); the key is the node's default name (DESIGN.md, ROS names).
#: From the one table of nodes, :data:`gauge_ros.nodes.launch_table.NODES`.
NODE_CLASSES: dict[str, tuple] = {e.name: (e.module, e.cls) for e in NODES}
OPTIONAL_NODES = tuple(e.name for e in NODES if e.optional)


def launch_scripts_dir() -> Path:
    """``launch_scripts/`` of this checkout, else of the install (``share/gauge_ros``)."""
    here = Path(__file__).resolve().parents[2] / 'launch_scripts'
    if here.is_dir():
        return here
    return Path(sys.prefix) / 'share' / 'gauge_ros' / 'launch_scripts'


def module_available(module: str) -> bool:
    """``module`` can be imported (found, not imported)."""
    try:
        return importlib.util.find_spec(module) is not None
    except (ImportError, ValueError):
        return False


@dataclass
class NodeLaunch:
    """One node of a plan: its name, module, class and parameter overrides."""

    name: str
    module: str
    cls: str
    overrides: dict[str, object] = field(default_factory=dict)


@dataclass
class LaunchPlan:
    """The nodes to start, their parameter files, namespace, remappings and notes."""

    nodes: list[NodeLaunch]
    params_files: list[str] = field(default_factory=list)
    namespace: str = ''
    notes: list[str] = field(default_factory=list)
    parameter_services: bool = True
    remaps: list[str] = field(default_factory=list)  # ROS remapping rules FROM:=TO, every node

    def node(self, name: str) -> NodeLaunch:
        """The plan's node ``name`` (KeyError if it has none)."""
        for n in self.nodes:
            if n.name == name:
                return n
        raise KeyError(name)

    def fq_name(self, name: str) -> str:
        """``/<namespace>/<name>``."""
        ns = self.namespace.strip('/')
        return f'/{ns}/{name}' if ns else f'/{name}'

    def write_overrides(self, folder: str) -> str | None:
        """The per-node overrides as one ROS 2 parameter YAML (fully qualified node names)."""
        doc = {
            self.fq_name(n.name): {'ros__parameters': dict(n.overrides)}
            for n in self.nodes
            if n.overrides
        }
        if not doc:
            return None
        path = Path(folder) / 'gauge_ros_overrides.yaml'
        path.write_text(yaml.safe_dump(doc, sort_keys=False))
        return str(path)

    def ros_args(self, overrides_file: str | None, folder: str | None = None) -> list[str]:
        """``--ros-args`` of every node: namespace, remappings, parameter files, overrides
        (``folder``: where the namespaced copies of the parameter files go, see
        :func:`namespaced_params_file`; None: the files as they are)."""
        args = ['--ros-args']
        if self.namespace.strip('/'):
            args += ['-r', f'__ns:=/{self.namespace.strip("/")}']
        for rule in self.remaps:
            args += ['-r', rule]
        for i, f in enumerate(self.params_files):
            if folder is not None:
                f = namespaced_params_file(str(f), self.namespace, folder, i)
            args += ['--params-file', str(f)]
        if overrides_file:
            args += ['--params-file', overrides_file]
        return args


def namespaced_params_file(path: str, namespace: str, folder: str, index: int = 0) -> str:
    """``path``, or in a namespace a copy of it in ``folder`` whose node sections are keyed
    by the node's fully qualified name (``sim:`` -> ``/r1/sim:``).

    rcl matches a plain key such as ``sim:`` to the node ``/sim`` only, so a robot's
    ``config/<robot>.yaml`` would not reach ``/r1/sim``; wildcard (``/**``) and absolute
    (``/r1/gauge``) keys are kept as written.

    Args:
        path: a ROS 2 parameter YAML (checked by :func:`check_params_file`).
        namespace: the plan's namespace ('' or '/': none, ``path`` is returned).
        folder: where the copy is written.
        index: the file's place in the plan (keeps copies of same-named files apart).

    Returns:
        The file to pass with ``--params-file``.
    """
    ns = namespace.strip('/')
    if not ns:
        return path
    doc = yaml.safe_load(Path(path).read_text()) or {}
    out = {(k if str(k).startswith('/') else f'/{ns}/{k}'): v for k, v in doc.items()}
    dest = Path(folder) / f'params_{index}_{Path(path).name}'
    dest.write_text(yaml.safe_dump(out, sort_keys=False))
    return str(dest)


def make_plan(
    names: list[str],
    params_files: Iterable[str | Path | None] = (),
    namespace: str = '',
    overrides: dict[str, dict[str, object]] | None = None,
    log: Callable[[str], None] | None = None,
) -> LaunchPlan:
    """A plan for the nodes ``names`` (keys of :data:`NODE_CLASSES`); optional ones are skipped
    with a note when their module is missing."""
    log = log or (lambda s: None)
    overrides = overrides or {}
    nodes: list[NodeLaunch] = []
    notes: list[str] = []
    for name in names:
        module, cls = NODE_CLASSES[name]
        if name in OPTIONAL_NODES and not module_available(module):
            note = f'{name} node skipped: {module} is not available in this installation'
            notes.append(note)
            log(note)
            continue
        nodes.append(NodeLaunch(name, module, cls, dict(overrides.get(name, {}))))
    for name in overrides:
        if name not in NODE_CLASSES:
            raise GaugeRosError(
                f'unknown node {name!r} in parameter overrides (nodes: {", ".join(NODE_CLASSES)})'
            )
    files = []
    for f in params_files:
        if f is None:
            continue
        p = Path(f)
        if not p.is_file():
            raise GaugeRosError(f'parameter file not found: {f}')
        check_params_file(p)
        files.append(str(p))
    return LaunchPlan(nodes, files, namespace, notes)


def check_params_file(path: Path) -> None:
    """One-line error for a parameter file rcl would reject with a long message."""
    try:
        doc = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise GaugeRosError(f'{path}: not valid YAML ({str(exc).splitlines()[0]})') from None
    if doc is None:
        return
    if not isinstance(doc, dict):
        raise GaugeRosError(f'{path}: expected "<node>: ros__parameters: ..." mappings')
    for key, val in doc.items():
        if not isinstance(val, dict) or 'ros__parameters' not in val:
            raise GaugeRosError(f'{path}: entry {key!r} has no ros__parameters mapping')


def parse_set(items: Iterable[str] | None) -> dict[str, dict[str, object]]:
    """``['gauge.diagnostics_period=0.2', 'sim.gravity=[0,0,-9.81]']`` -> overrides per node."""
    out: dict[str, dict[str, object]] = {}
    for item in items or ():
        key, sep, value = item.partition('=')
        node, dot, param = key.partition('.')
        if not sep or not dot or not node or not param:
            raise GaugeRosError(f'--set {item!r}: expected NODE.PARAMETER=VALUE')
        try:
            parsed = yaml.safe_load(value)
        except yaml.YAMLError:
            parsed = value
        out.setdefault(node.strip(), {})[param.strip()] = parsed
    return out


def merge(*dicts: dict[str, dict[str, object]] | None) -> dict[str, dict[str, object]]:
    """Per-node overrides merged in order (a later value wins)."""
    out: dict[str, dict[str, object]] = {}
    for d in dicts:
        for node, params in (d or {}).items():
            out.setdefault(node, {}).update(params)
    return out


# --------------------------------------------------------------------------------------------
# composed: all nodes in this process, one executor
# --------------------------------------------------------------------------------------------
def create_nodes(
    plan: LaunchPlan,
    context: Context | None = None,
    overrides_dir: str | None = None,
    log: Callable[[str], None] | None = None,
) -> list[Node]:
    """Instantiate the plan's nodes in this process (rclpy must be initialised)."""
    log = log or (lambda s: None)
    own_dir = None
    if overrides_dir is None:
        own_dir = tempfile.mkdtemp(prefix='gauge_ros_launch_')
        overrides_dir = own_dir
    ovr = plan.write_overrides(overrides_dir)
    cli_args = plan.ros_args(ovr, overrides_dir)
    nodes = []
    try:
        for n in plan.nodes:
            cls = getattr(importlib.import_module(n.module), n.cls)
            kwargs: dict[str, Any] = {'cli_args': cli_args}
            if not plan.parameter_services:
                kwargs['start_parameter_services'] = False
            if context is not None:
                kwargs['context'] = context
            if plan.namespace.strip('/'):
                kwargs['namespace'] = '/' + plan.namespace.strip('/')
            nodes.append(cls(**kwargs))
            log(f'composed {n.name} ({n.module}.{n.cls})')
    except Exception:
        for node in nodes:
            destroy(node)
        raise
    return nodes


def destroy(node: Node) -> None:
    """``node.destroy_node()``; errors (the context going down) are ignored."""
    try:
        node.destroy_node()
    except Exception:
        pass


EXECUTORS = ('single', 'multi', 'events')


def make_executor(kind: str = 'single', context: Context | None = None) -> Executor:
    """'single': SingleThreadedExecutor, 'multi': MultiThreadedExecutor (2 threads).

    (rclpy.experimental.EventsExecutor of kilted 9.1.2 was tried: it stopped delivering
    joint_states after the first few messages here, so it is not offered.)"""
    from rclpy.executors import (  # noqa: PLC0415 - rclpy only when composing
        MultiThreadedExecutor,
        SingleThreadedExecutor,
    )

    kw: dict[str, Any] = {} if context is None else {'context': context}
    if kind == 'multi':
        return MultiThreadedExecutor(num_threads=2, **kw)
    if kind == 'single':
        return SingleThreadedExecutor(**kw)
    if kind == 'events':
        from rclpy.experimental import EventsExecutor  # noqa: PLC0415 - rclpy only when composing

        return EventsExecutor(**kw)
    raise GaugeRosError(f'unknown executor {kind!r} (choose from {", ".join(EXECUTORS)})')


#: nodes ``run_composed`` may start as their own processes (``separate``, launcher option
#: ``--separate NODE``): the logger takes every message of every topic (~4000/s at 500 Hz) and,
#: composed, nobody in the process reads the shape estimator's shape_state (the gauge node
#: evaluates the model itself), so either can move to the second core.  The planner's solve
#: holds the GIL and the executor for its whole length (0.2 s for G1's velocity objective,
#: seconds for the effort objective), so composed it would stall every joint_states callback of
#: the gauge node and the estimator meanwhile: it runs separately by default.
#: The Foxglove server (``--foxglove``, not in the node table: it has no ros2 launch entry)
#: forwards every message of every topic, so it runs on its own too.
SEPARABLE = ('logger', 'shape_estimator', 'planner', 'foxglove')
#: nodes ``run_composed`` starts as their own processes unless told to compose them (launcher
#: option ``--compose NODE``).
SEPARATE_BY_DEFAULT: tuple[str, ...] = ('planner', 'foxglove')


def separate_nodes(separate: Iterable[str] = (), compose: Iterable[str] = ()) -> tuple[str, ...]:
    """The nodes a composed launch runs as their own processes: :data:`SEPARATE_BY_DEFAULT`
    plus ``separate``, less ``compose`` (in :data:`SEPARABLE` order).

    Args:
        separate: nodes to run separately besides the default ones (``--separate``).
        compose: nodes to keep in the launcher's process (``--compose``).

    Returns:
        The node names, a subset of :data:`SEPARABLE`.

    Raises:
        GaugeRosError: a node named in both, or a name not in :data:`SEPARABLE`.
    """
    sep, comp = set(separate), set(compose)
    unknown = (sep | comp) - set(SEPARABLE)
    if unknown:
        raise GaugeRosError(
            f'cannot run {", ".join(sorted(unknown))} separately '
            f'(separable: {", ".join(SEPARABLE)})'
        )
    both = sep & comp
    if both:
        raise GaugeRosError(f'{", ".join(sorted(both))}: both --separate and --compose')
    return tuple(n for n in SEPARABLE if (n in sep or n in SEPARATE_BY_DEFAULT) and n not in comp)


#: a node started on its own by run_composed: (name, process, output pump, ready)
_Separate = tuple[str, subprocess.Popen, threading.Thread, threading.Event]


def _start_separate(
    plan: LaunchPlan, names: Iterable[str], overrides_dir: str, log: Callable[[str], None]
) -> list[_Separate]:
    """Start the plan's nodes ``names`` as child processes (same parameter files); wait until
    each has created its node (its first output line), at most 20 s.

    Their overrides file goes to a folder of its own under ``overrides_dir``: the composed
    nodes' file (:func:`create_nodes`, same name) must not replace it before a child has read
    it (it did: the separate nodes started without ``--set``, ``urdf_path`` and
    ``use_sim_time``)."""
    own = Path(overrides_dir) / 'separate'
    own.mkdir(exist_ok=True)
    ovr = plan.write_overrides(str(own))
    args = plan.ros_args(ovr, str(own))
    procs: list[_Separate] = []
    for n in plan.nodes:
        if n.name not in names:
            continue
        proc = subprocess.Popen(
            [sys.executable, '-m', n.module, *args],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            bufsize=1,
            preexec_fn=_pdeathsig,
            env=dict(os.environ),
        )
        ready = threading.Event()

        def pump(
            name: str = n.name, proc: subprocess.Popen = proc, ready: threading.Event = ready
        ) -> None:
            assert proc.stdout is not None  # stdout=PIPE
            tag = ']: '  # rclpy's log line "[INFO] [...] [<node>]: ...": the node exists
            for line in proc.stdout:
                if tag in line or 'writing' in line:
                    ready.set()
                _emit(f'[{name}] {line.rstrip()}')
            ready.set()

        th = threading.Thread(target=pump, daemon=True)
        th.start()
        log(f'composed launcher: {n.name} runs in its own process (pid {proc.pid})')
        procs.append((n.name, proc, th, ready))
    return procs


def _emit(line: str) -> None:
    """One line of the launcher's output on stderr, in one write: the separate nodes' output
    pumps and the launcher write from different threads (print's separate newline let two
    lines run together)."""
    sys.stderr.write(line + '\n')
    sys.stderr.flush()


def _wait_separate(procs: list[_Separate], timeout: float = 30.0) -> None:
    deadline = time.monotonic() + timeout
    for _name, proc, _th, ready in procs:
        while not ready.is_set() and time.monotonic() < deadline and proc.poll() is None:
            ready.wait(0.05)


def _stop_separate(
    procs: list[_Separate], log: Callable[[str], None], timeout: float = 20.0
) -> bool:
    ok = True
    for _name, proc, _th, _ready in procs:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
    for name, proc, th, _ready in procs:
        try:
            rc = proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            rc = proc.wait(5)
        th.join(2.0)
        if rc != 0:
            ok = False
            log(f'composed launcher: {name} process exited with status {rc}')
    return ok


def run_composed(
    plan: LaunchPlan,
    executor: str = 'single',
    log: Callable[[str], None] | None = None,
    separate: Iterable[str] = SEPARATE_BY_DEFAULT,
) -> int:
    """Compose the plan's nodes in this process on one executor; spin until SIGINT/SIGTERM.

    Nodes named in ``separate`` (of :data:`SEPARABLE`; default :data:`SEPARATE_BY_DEFAULT`,
    the planner) run as their own processes beside it, with the same ``--ros-args``
    (namespace, remappings, parameter files, overrides; started first, so the bag has the whole
    run; stopped last, after SIGINT, so it closes with everything; ``PR_SET_PDEATHSIG``, so a
    killed launcher takes them along).  ``separate=()`` composes every node.
    SIGINT/SIGTERM only set a flag (:class:`~gauge_ros.nodes.lifecycle.StopFlag`); the spin loop
    ends, node threads (the sim loop) stop, nodes are destroyed, then rclpy shuts down."""
    # rclpy (about 1 s) only when composing: the CLI builds and prints plans without it
    import rclpy  # noqa: PLC0415 - rclpy only when composing
    from rclpy.signals import SignalHandlerOptions  # noqa: PLC0415 - rclpy only when composing

    from gauge_ros.nodes.lifecycle import (  # noqa: PLC0415 - imports rclpy
        StopFlag,
        drain,
        spin_until_stopped,
        stop_node_threads,
    )

    log = log or _emit
    stop = StopFlag()
    nodes = []
    ex = None
    procs = []
    rc = 0
    separate = tuple(n for n in (separate or ()) if any(p.name == n for p in plan.nodes))
    try:
        with tempfile.TemporaryDirectory(prefix='gauge_ros_launch_') as tmp:
            if separate:
                procs = _start_separate(plan, separate, tmp, log)
            in_proc = LaunchPlan(
                [n for n in plan.nodes if n.name not in separate],
                plan.params_files,
                plan.namespace,
                plan.notes,
                plan.parameter_services,
                plan.remaps,
            )
            if stop.is_set():
                return 0
            rclpy.init(args=None, signal_handler_options=SignalHandlerOptions.NO)
            try:
                nodes = create_nodes(in_proc, overrides_dir=tmp, log=log)
                ex = make_executor(executor)
                for node in nodes:
                    ex.add_node(node)
                _wait_separate(procs)  # the logger records from the first sim sample on
                log(
                    f'composed {len(nodes)} nodes on a {type(ex).__name__}: '
                    f'{", ".join(n.get_fully_qualified_name() for n in nodes)}'
                )
                spin_until_stopped(ex, stop)
            except KeyboardInterrupt:  # Ctrl-C while the nodes were still being built
                pass
            finally:
                stop.set()
                log('shutting down')
                stop_node_threads(nodes)  # the sim loop stops before anything is destroyed
                if ex is not None and rclpy.ok():
                    t_drain = time.monotonic()
                    drain(ex)  # the backlog of a process behind real time: still recorded
                    if time.monotonic() - t_drain > 0.5:
                        log(f'ran the queued messages for {time.monotonic() - t_drain:.1f} s')
                for node in reversed(nodes):
                    try:
                        if ex is not None:
                            ex.remove_node(node)
                    except Exception:
                        pass
                    destroy(node)
                if ex is not None:
                    try:
                        ex.shutdown(timeout_sec=2.0)
                    except Exception:
                        pass
                rclpy.try_shutdown()
    finally:
        if procs and not _stop_separate(procs, log):
            rc = 1
        stop.restore()
    return rc


# --------------------------------------------------------------------------------------------
# processes: one node per process under the supervisor
# --------------------------------------------------------------------------------------------
def child_specs(plan: LaunchPlan, overrides_dir: str) -> list[ChildSpec]:
    """One supervisor child per node of ``plan``: ``python -m <module> --ros-args ...``."""
    ovr = plan.write_overrides(overrides_dir)
    args = plan.ros_args(ovr, overrides_dir)
    return [
        ChildSpec(n.name, [sys.executable, '-m', n.module, *args], env=dict(os.environ))
        for n in plan.nodes
    ]


def run_processes(
    plan: LaunchPlan, respawn: bool = False, log: Callable[[str], None] | None = None
) -> int:
    """Run every node of ``plan`` as its own process under a :class:`Supervisor`; its code."""
    with tempfile.TemporaryDirectory(prefix='gauge_ros_launch_') as tmp:
        sup = Supervisor(child_specs(plan, tmp), respawn=respawn, log=log)
        return sup.run()
