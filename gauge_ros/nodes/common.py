"""Pieces every gauge_ros node shares: the robot model source, joint-state mapping, diagnostics.

* :class:`RobotModelSource` turns a URDF (``robot_description`` topic, transient_local as
  robot_state_publisher serves it, or the ``robot_description`` / ``urdf_path`` parameters)
  into a :class:`gauge_ros.model.FreeFloatingModel` and rebuilds it whenever the description
  changes.  A broken description is counted and reported; the node keeps its previous model.
* :class:`JointStateMapper` maps a sensor_msgs/JointState onto the model's shape coordinates
  ``q`` (one per movable joint, model order: the shape space of paper eq. (1) ``x = R s``), and
  classifies bad samples by kind (NaN, unknown joint, mismatched lengths).
* :class:`Diagnostics` counts bad messages per kind, measures the input rate, carries values
  such as the condition number of the locked inertia ``I^S`` and publishes a
  diagnostic_msgs/DiagnosticArray on ``/diagnostics``.

Nothing here raises out of a callback: nodes never die of a bad message.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable
from pathlib import Path

import numpy as np

from gauge_ros.errors import GaugeRosError

#: QoS depth of high-rate subscriptions (joint_states, shape_state, imu): large enough that a
#: burst (faster than real time simulation, a GC pause) is queued rather than dropped.
SENSOR_DEPTH = 1000


def latched_qos(depth: int = 1):
    """Reliable + transient_local, as robot_state_publisher offers ``robot_description``."""
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL,
    )


def sensor_qos(depth: int = SENSOR_DEPTH):
    """Reliable, volatile, deep queue: every joint sample counts for the attitude integral."""
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    return QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE)


def create_quiet_publisher(node, msg_type, topic: str, qos):
    """A publisher without rclpy's default QoS-event handlers.

    rclpy adds two event handlers (incompatible QoS, incompatible type) to every publisher and
    subscription, and the executor rebuilds them into every wait set: with a dozen publishers
    that is most of the per-message executor cost at 1 kHz.  The subscriber side still warns
    about incompatible QoS, so our publishers go without.
    """
    from rclpy.event_handler import PublisherEventCallbacks

    return node.create_publisher(
        msg_type, topic, qos, event_callbacks=PublisherEventCallbacks(use_default_callbacks=False)
    )


def declare(node, name: str, default, description: str = ''):
    """Declare a parameter (idempotent) and return its value, coerced to the default's type.

    Numbers are declared with dynamic typing so ``rate: 100`` works where 100.0 is expected;
    a value that cannot be converted raises a one-line :class:`GaugeRosError`.
    """
    from rcl_interfaces.msg import ParameterDescriptor

    if not node.has_parameter(name):
        dynamic = isinstance(default, (int, float)) and not isinstance(default, bool)
        try:
            node.declare_parameter(
                name, default, ParameterDescriptor(description=description, dynamic_typing=dynamic)
            )
        except Exception as exc:
            raise GaugeRosError(f'{node.get_name()}: parameter {name}: {one_line(exc)}') from None
    value = node.get_parameter(name).value
    try:
        if isinstance(default, bool):
            if not isinstance(value, bool):
                raise ValueError
        elif isinstance(default, float):
            value = float(value)
        elif isinstance(default, int):
            value = int(value)
        elif isinstance(default, str):
            value = '' if value is None else str(value)
    except (TypeError, ValueError):
        raise GaugeRosError(
            f'{node.get_name()}: parameter {name}={value!r}: expected {type(default).__name__}'
        ) from None
    return value


def declare_list(node, name: str, kind: str = 'string', description: str = '') -> list:
    """Declare a list parameter that may be empty (ROS YAML ``[]`` has no type) and return it.

    ``kind``: 'string', 'double', 'integer' or 'bool'.  Unset or ``[]`` -> ``[]``.
    """
    from rcl_interfaces.msg import ParameterDescriptor
    from rclpy.exceptions import ParameterUninitializedException
    from rclpy.parameter import Parameter

    ptype = {
        'string': Parameter.Type.STRING_ARRAY,
        'double': Parameter.Type.DOUBLE_ARRAY,
        'integer': Parameter.Type.INTEGER_ARRAY,
        'bool': Parameter.Type.BOOL_ARRAY,
    }[kind]
    if not node.has_parameter(name):
        try:
            node.declare_parameter(name, ptype, ParameterDescriptor(description=description))
        except ParameterUninitializedException:
            pass
    try:
        value = node.get_parameter(name).value
    except ParameterUninitializedException:
        return []
    return list(value) if value is not None else []


def one_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return f'{type(exc).__name__}: {text[0] if text else ""}'.rstrip(': ')


# --------------------------------------------------------------------------------------------
# diagnostics
# --------------------------------------------------------------------------------------------
class Diagnostics:
    """Bad-message counts, input rate and named values of one node on ``/diagnostics``.

    ``bad(kind, detail)`` counts a rejected message (and logs the first of each kind, then
    every ``log_every``-th); ``tick()`` counts a good one; ``set(key, value)`` adds a value to
    the report.  ``publish()`` runs from a timer every ``diagnostics_period`` seconds
    (parameter, default 1.0) and on the first bad message of a new kind.
    """

    def __init__(self, node, name: str | None = None, hardware_id: str = '', log_every: int = 1000):
        from diagnostic_msgs.msg import DiagnosticArray

        self.node = node
        self.name = name or f'gauge_ros: {node.get_fully_qualified_name()}'
        self.hardware_id = hardware_id
        self.log_every = max(1, int(log_every))
        self.counts: dict[str, int] = {}
        self.last_detail: dict[str, str] = {}
        self.values: dict[str, str] = {}
        self.good = 0
        self.waiting: str | None = None
        self._rate = 0.0
        self._rate_mark = (time.monotonic(), 0)
        self._bad_mark = 0
        self._array_type = DiagnosticArray
        self.pub = create_quiet_publisher(node, DiagnosticArray, '/diagnostics', 10)
        period = float(
            declare(
                node, 'diagnostics_period', 1.0, 'seconds between /diagnostics reports (0 = off)'
            )
        )
        self.timer = node.create_timer(period, self.publish) if period > 0 else None

    # counting -------------------------------------------------------------------------------
    def tick(self) -> None:
        self.good += 1

    def bad(self, kind: str, detail: str = '') -> None:
        n = self.counts.get(kind, 0) + 1
        self.counts[kind] = n
        if detail:
            self.last_detail[kind] = detail
        if n == 1 or n % self.log_every == 0:
            self.node.get_logger().warning(
                f'bad message ({kind}, {n} so far): {detail}'
                if detail
                else f'bad message ({kind}, {n} so far)'
            )
        if n == 1:
            self.publish()

    def set(self, key: str, value) -> None:
        if isinstance(value, float):
            value = f'{value:.6g}'
        self.values[key] = str(value)

    @property
    def total_bad(self) -> int:
        return sum(self.counts.values())

    def rate(self) -> float:
        now, n = time.monotonic(), self.good
        t0, n0 = self._rate_mark
        if now - t0 > 1e-3:
            self._rate = (n - n0) / (now - t0)
            self._rate_mark = (now, n)
        return self._rate

    # report -----------------------------------------------------------------------------------
    def status(self):
        from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

        st = DiagnosticStatus()
        st.name = self.name
        st.hardware_id = self.hardware_id
        bad_now = self.total_bad
        new_bad = bad_now - self._bad_mark
        self._bad_mark = bad_now
        if self.waiting:
            st.level, st.message = DiagnosticStatus.WARN, self.waiting
        elif new_bad:
            kinds = ', '.join(f'{k}={v}' for k, v in sorted(self.counts.items()))
            st.level, st.message = (
                DiagnosticStatus.WARN,
                f'{new_bad} bad messages since last report ({kinds})',
            )
        else:
            st.level, st.message = DiagnosticStatus.OK, 'ok'
        values = [
            KeyValue(key='rate_hz', value=f'{self.rate():.1f}'),
            KeyValue(key='messages', value=str(self.good)),
            KeyValue(key='bad_messages', value=str(bad_now)),
        ]
        values += [KeyValue(key=f'bad.{k}', value=str(v)) for k, v in sorted(self.counts.items())]
        values += [
            KeyValue(key=f'last.{k}', value=v[:200]) for k, v in sorted(self.last_detail.items())
        ]
        values += [KeyValue(key=k, value=v) for k, v in sorted(self.values.items())]
        st.values = values
        return st

    def publish(self) -> None:
        try:
            arr = self._array_type()
            arr.header.stamp = self.node.get_clock().now().to_msg()
            arr.status = [self.status()]
            self.pub.publish(arr)
        except Exception:  # context shutting down: nothing to report to
            pass


def parse_diagnostics(msg, name_contains: str = '') -> dict[str, dict[str, str]]:
    """DiagnosticArray -> {status name: {key: value, 'level': .., 'message': ..}} (tests, tools)."""
    out = {}
    for st in msg.status:
        if name_contains and name_contains not in st.name:
            continue
        d = {kv.key: kv.value for kv in st.values}
        d['level'] = (
            int.from_bytes(st.level, 'little') if isinstance(st.level, bytes) else int(st.level)
        )
        d['message'] = st.message
        out[st.name] = d
    return out


# --------------------------------------------------------------------------------------------
# robot model
# --------------------------------------------------------------------------------------------
class RobotModelSource:
    """The free-floating robot model of a node, from a parameter or the ``robot_description`` topic.

    Parameters (declared on ``node``):
      ``robot_description`` (URDF text), ``urdf_path`` (file path, bundled robot name or
      example-robot-data name, see :func:`gauge_ros.model.robots.resolve_robot`),
      ``reference_frame`` (link whose attitude R is tracked; '' = URDF root link).
    With neither parameter set it subscribes to ``robot_description`` (std_msgs/String,
    transient_local) and logs once that it waits.  ``on_model(model)`` is called on every
    (re)build; a description that cannot be built is counted (``bad_robot_description``) and
    reported, and the previous model stays in use.
    """

    def __init__(
        self,
        node,
        on_model: Callable,
        diagnostics: Diagnostics | None = None,
        topic: str = 'robot_description',
        model_kwargs: dict | None = None,
    ):
        self.node = node
        self.model_kwargs = dict(model_kwargs or {})
        self.on_model = on_model
        self.diagnostics = diagnostics
        self.model = None
        self.source = ''
        self.builds = 0
        self._xml = None
        self._frame = None
        self._waiting_logged = False
        self._rebuild_timer = None
        self._topic_xml = None
        self._description = declare(
            node,
            'robot_description',
            '',
            'URDF text; overrides urdf_path and the robot_description topic',
        )
        self._urdf_path = declare(
            node, 'urdf_path', '', 'URDF file, bundled robot name or example-robot-data robot name'
        )
        self._reference_frame = declare(
            node, 'reference_frame', '', "link whose attitude is tracked ('' = URDF root link)"
        )
        self.sub = None
        from std_msgs.msg import String

        self.sub = node.create_subscription(String, topic, self._on_topic, latched_qos())
        node.add_on_set_parameters_callback(self._on_params)
        if not self._from_params():
            self._wait_note()

    # sources ---------------------------------------------------------------------------------
    def _from_params(self) -> bool:
        if self._description:
            self._build(self._description, 'parameter robot_description')
            return True
        if self._urdf_path:
            try:
                from gauge_ros.model.robots import resolve_robot

                path = Path(resolve_robot(self._urdf_path))
                xml = path.read_text()
            except Exception as exc:
                self._report_bad(f'urdf_path {self._urdf_path!r}: {one_line(exc)}')
                return True
            self._build(xml, f'urdf_path {path}')
            return True
        return False

    def _on_topic(self, msg) -> None:
        self._topic_xml = msg.data
        if self._description or self._urdf_path:
            return  # parameters take precedence
        self._build(msg.data, 'topic robot_description')

    def _on_params(self, params):
        from rcl_interfaces.msg import SetParametersResult

        changed = False
        for p in params:
            if p.name == 'robot_description':
                self._description, changed = str(p.value or ''), True
            elif p.name == 'urdf_path':
                self._urdf_path, changed = str(p.value or ''), True
            elif p.name == 'reference_frame':
                self._reference_frame, changed = str(p.value or ''), True
        if changed and self._rebuild_timer is None:
            # rebuild after the parameters are stored (this callback runs before that)
            self._rebuild_timer = self.node.create_timer(0.0, self._rebuild_once)
        return SetParametersResult(successful=True)

    def _rebuild_once(self):
        timer, self._rebuild_timer = self._rebuild_timer, None
        if timer is not None:
            timer.cancel()
            self.node.destroy_timer(timer)
        if not self._from_params():
            if self._topic_xml is not None:
                self._build(self._topic_xml, 'topic robot_description')
            else:
                self._wait_note()

    # building --------------------------------------------------------------------------------
    def _wait_note(self):
        text = (
            "waiting for the robot model: topic 'robot_description' (transient_local) "
            "or parameter robot_description / urdf_path"
        )
        if self.diagnostics is not None:
            self.diagnostics.waiting = text
        if not self._waiting_logged:
            self._waiting_logged = True
            self.node.get_logger().info(text)

    def _report_bad(self, text: str):
        if self.diagnostics is not None:
            self.diagnostics.bad('bad_robot_description', text)
        else:
            self.node.get_logger().error(f'robot_description: {text}')
        if self.model is None:
            self._wait_note()
        else:
            self.node.get_logger().warning(f'keeping the previous robot model ({self.source})')

    def _build(self, xml: str, source: str) -> None:
        frame = self._reference_frame or None
        if xml == self._xml and frame == self._frame and self.model is not None:
            return  # same description again (transient_local re-delivery)
        try:
            from gauge_ros.model import FreeFloatingModel

            if not xml or not xml.strip():
                raise GaugeRosError('empty robot_description')
            model = FreeFloatingModel.from_urdf_string(
                xml, reference_frame=frame, **self.model_kwargs
            )
        except Exception as exc:
            self._xml, self._frame = xml, frame  # do not retry the same broken text
            self._report_bad(f'{source}: {one_line(exc)}')
            return
        self._xml, self._frame = xml, frame
        try:
            self.on_model(model)
        except Exception as exc:
            self._report_bad(f'{source}: {one_line(exc)}')
            return
        self.model = model
        self.source = source
        self.builds += 1
        if self.diagnostics is not None:
            self.diagnostics.waiting = None
            self.diagnostics.set(
                'model',
                f'{len(model.joint_names)} joints, {model.total_mass:.4g} kg, '
                f'reference frame {model.reference_frame} ({source})',
            )
            self.diagnostics.set('model_builds', self.builds)
        self.node.get_logger().info(
            f'robot model {"re" if self.builds > 1 else ""}built from {source}: '
            f'{len(model.joint_names)} movable joints, total mass {model.total_mass:.4g} kg, '
            f'reference frame {model.reference_frame}'
        )


# --------------------------------------------------------------------------------------------
# joint states -> shape coordinates
# --------------------------------------------------------------------------------------------
class BadSample(GaugeRosError):
    """A message that cannot be used; ``kind`` names the counter it goes to."""

    def __init__(self, kind: str, detail: str):
        super().__init__(detail)
        self.kind = kind


def parse_fixed_joints(items: Iterable[str]) -> dict[str, float]:
    """``['elbow', 'wrist=0.3']`` -> ``{'elbow': 0.0, 'wrist': 0.3}`` (rad or m)."""
    out: dict[str, float] = {}
    for item in items or ():
        item = str(item).strip()
        if not item:
            continue
        name, _, value = item.partition('=')
        try:
            out[name.strip()] = float(value) if value.strip() else 0.0
        except ValueError:
            raise GaugeRosError(
                f'fixed_joints entry {item!r}: expected NAME or NAME=VALUE'
            ) from None
    return out


def declare_shape_params(node):
    """``ignore_joints`` and ``fixed_joints`` of a node that maps joint states to the shape.

    Returns the model keyword arguments: ``ignore_joints`` (names skipped in joint_states) and
    ``locked_joints`` ({name: value}: held rigid, removed from the shape space).
    """
    ignore = declare_list(
        node,
        'ignore_joints',
        'string',
        'joint names in joint_states to skip (e.g. grippers not in the URDF)',
    )
    fixed = declare_list(
        node,
        'fixed_joints',
        'string',
        'joints held rigid: NAME (at 0) or NAME=VALUE; removed from the shape space',
    )
    return {
        'ignore_joints': [str(n) for n in ignore if str(n)],
        'locked_joints': parse_fixed_joints(fixed),
    }


class JointStateMapper:
    """sensor_msgs/JointState -> ``(q, qdot)`` in the model's joint order, fast and strict.

    * joints in ``ignore_joints`` or in the model's own ``ignore_joints`` (held joints, fixed
      URDF joints) are skipped wherever they appear;
    * joints missing from a message keep their last value (robots that split joint_states),
      velocity 0;
    * raises :class:`BadSample` with kind ``length_mismatch``, ``nan`` or ``unknown_joint``.
    ``qdot`` is None when the message carries no velocities.  The name -> index plan of a
    message layout is computed once and cached (the hot path is two numpy gathers).
    """

    def __init__(self, model, ignore_joints=()):
        self.names = list(model.joint_names)
        self.index = {n: i for i, n in enumerate(self.names)}
        self.ignore = set(ignore_joints or ()) | set(getattr(model, 'ignore_joints', ()) or ())
        self.q = np.array(model.neutral(), dtype=float)
        self._cache: dict[tuple, tuple] = {}

    def _plan(self, names: tuple):
        plan = self._cache.get(names)
        if plan is None:
            msg_idx, model_idx, unknown = [], [], []
            for k, n in enumerate(names):
                if n in self.ignore:
                    continue
                i = self.index.get(n)
                if i is None:
                    unknown.append(n)
                else:
                    msg_idx.append(k)
                    model_idx.append(i)
            if unknown:
                raise BadSample(
                    'unknown_joint',
                    f'joints not in the robot model: {unknown[:5]}'
                    + (f' (+{len(unknown) - 5} more)' if len(unknown) > 5 else '')
                    + ' (list them in parameter ignore_joints to skip them)',
                )
            if len(set(names)) != len(names):
                raise BadSample('length_mismatch', 'joint names repeat in one message')
            plan = (np.array(msg_idx, dtype=int), np.array(model_idx, dtype=int))
            if len(self._cache) > 64:
                self._cache.clear()
            self._cache[names] = plan
        return plan

    def map(self, names, positions, velocities=None):
        names = tuple(names)
        n = len(names)
        pos = np.asarray(positions, dtype=float)
        if pos.shape != (n,):
            raise BadSample('length_mismatch', f'{n} names but {pos.size} positions')
        vel = None
        if velocities is not None and len(velocities):
            vel = np.asarray(velocities, dtype=float)
            if vel.shape != (n,):
                raise BadSample('length_mismatch', f'{n} names but {vel.size} velocities')
        msg_idx, model_idx = self._plan(names)
        p = pos[msg_idx]
        if not np.isfinite(p).all():
            bad = [names[k] for k in msg_idx[~np.isfinite(p)]]
            raise BadSample('nan', f'non-finite positions for {bad[:5]}')
        q = self.q.copy()
        q[model_idx] = p
        qdot = None
        if vel is not None:
            v = vel[msg_idx]
            if not np.isfinite(v).all():
                bad = [names[k] for k in msg_idx[~np.isfinite(v)]]
                raise BadSample('nan', f'non-finite velocities for {bad[:5]}')
            qdot = np.zeros_like(q)
            qdot[model_idx] = v
        self.q = q
        return q, qdot


class StampGuard:
    """Message stamps must increase; a zero stamp (unset) takes the node clock.

    ``check(stamp_msg) -> t_ns`` raises :class:`BadSample` (``stamp_backwards`` or
    ``stamp_repeated``); a message with a stamp at or before the last accepted one would break
    the time integral of Omega (paper eq. for dR/dt = R [omega]x).
    """

    def __init__(self, node):
        self.node = node
        self.last_ns: int | None = None

    def check(self, stamp) -> int:
        t = int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)
        if t == 0:
            t = self.node.get_clock().now().nanoseconds
        last = self.last_ns
        if last is not None and t <= last:
            if t == last:
                raise BadSample(
                    'stamp_repeated', f'stamp {t * 1e-9:.9f} s repeats the previous one'
                )
            raise BadSample(
                'stamp_backwards',
                f'stamp {t * 1e-9:.9f} s is {(last - t) * 1e-9:.6f} s before the previous one',
            )
        return t

    def accept(self, t_ns: int) -> None:
        self.last_ns = t_ns

    def reset(self) -> None:
        self.last_ns = None


class VelocityFallback:
    """qdot when a JointState has no velocities: backward difference (q_k - q_{k-1}) / dt."""

    def __init__(self):
        self.q = None
        self.t = None

    def __call__(self, t_ns: int, q, qdot):
        if qdot is None:
            if self.q is None or self.t is None or t_ns <= self.t or self.q.shape != q.shape:
                qdot = np.zeros_like(q)
            else:
                qdot = (q - self.q) / ((t_ns - self.t) * 1e-9)
        self.q, self.t = q, t_ns
        return qdot


def error_kind(exc: BaseException) -> str:
    """Counter name of an exception met while processing a message."""
    if isinstance(exc, BadSample):
        return exc.kind
    from gauge_ros.errors import BadInputError, DegenerateInertiaError, UnknownJointError

    if isinstance(exc, DegenerateInertiaError):
        return 'degenerate_inertia'
    if isinstance(exc, UnknownJointError):
        return 'unknown_joint'
    if isinstance(exc, BadInputError):
        return 'bad_input'
    return 'error'


def condition_number(inertia) -> float:
    """Condition number of the (symmetric positive) locked inertia I^S: max/min eigenvalue."""
    try:
        ev = np.linalg.eigvalsh(np.asarray(inertia, dtype=float))
        return float(ev[-1] / ev[0]) if ev[0] > 0 else math.inf
    except Exception:
        return math.nan


def quiet_signals() -> None:
    """Let rclpy's own SIGINT/SIGTERM handler stop the process (it shuts the context down and
    wakes the executor), without Python's KeyboardInterrupt landing at a random bytecode, e.g.
    inside rclpy's message take, where it surfaces as a RuntimeError with a traceback.
    Call before ``rclpy.init(signal_handler_options=SignalHandlerOptions.ALL)``."""
    import signal

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda signum, frame: None)


class StopFlag:
    """SIGINT/SIGTERM -> a flag the main loop polls; nothing is raised or shut down inside a
    signal handler.  (rclpy's own handler shuts the context down from its signal thread while
    the executor may be inside ``take_message``: that race gave ``RuntimeError: Unable to
    convert call argument '0' to Python object`` tracebacks at shutdown.)  A second signal
    while stopping restores the default action, so a third Ctrl-C kills."""

    def __init__(self):
        import signal
        import threading

        self.event = threading.Event()
        self._old = {}
        self._count = 0
        for sig in (signal.SIGINT, signal.SIGTERM):
            self._old[sig] = signal.signal(sig, self._on_signal)

    def _on_signal(self, signum, frame):
        import signal

        self._count += 1
        self.event.set()
        if self._count >= 2:
            signal.signal(signum, signal.SIG_DFL)

    def is_set(self) -> bool:
        return self.event.is_set()

    def set(self) -> None:
        self.event.set()

    def restore(self) -> None:
        import signal

        for sig, h in self._old.items():
            try:
                signal.signal(sig, h)
            except (TypeError, ValueError):
                pass
        self._old = {}


class BackgroundSpin:
    """Spin ``executor`` in a daemon thread until :meth:`stop` (test probes, the demo's client).

    Errors raised while the context goes down end the thread quietly."""

    def __init__(self, executor, timeout_sec: float = 0.05):
        import threading

        self.executor = executor
        self._timeout = timeout_sec
        self._stop = False
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self):
        while not self._stop:
            try:
                self.executor.spin_once(timeout_sec=self._timeout)
            except Exception:
                return

    def stop(self, join_timeout: float = 2.0) -> None:
        self._stop = True
        self.thread.join(join_timeout)


def stop_node_threads(nodes) -> None:
    """Call ``node.stop()`` where a node has one (its own threads, e.g. the sim loop), so they end
    before any node is destroyed; errors there never block the shutdown."""
    for node in nodes:
        st = getattr(node, 'stop', None)
        if callable(st):
            try:
                st()
            except Exception:
                pass


def spin_until_stopped(executor, stop: StopFlag, timeout_sec: float = 0.1) -> None:
    """Spin ``executor`` until ``stop`` is set or the context goes down.  Exceptions raised by a
    take/publish after the stop was requested (the shutdown race) are swallowed; others propagate."""
    import rclpy
    from rclpy.executors import ExternalShutdownException

    while not stop.is_set():
        try:
            executor.spin_once(timeout_sec=timeout_sec)
        except (KeyboardInterrupt, ExternalShutdownException):
            return
        except Exception:
            if stop.is_set() or not rclpy.ok():
                return
            raise


def spin_node_main(node_factory, args=None, name: str = 'gauge_ros node') -> int:
    """``main()`` of a node module: LOCALHOST discovery, init, spin until Ctrl-C/SIGTERM, clean exit.

    The signal only sets a flag (:class:`StopFlag`); the main thread then leaves the spin loop,
    stops the node's threads, destroys the node and shuts rclpy down, in that order."""
    import sys

    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    from gauge_ros.rosenv import ensure_local_discovery

    ensure_local_discovery(announce=lambda s: print(s, file=sys.stderr, flush=True))
    stop = StopFlag()
    rclpy.init(
        args=args if args is not None else sys.argv, signal_handler_options=SignalHandlerOptions.NO
    )
    node = None
    executor = None
    rc = 0
    try:
        node = node_factory()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        spin_until_stopped(executor, stop)
    except GaugeRosError as exc:
        print(f'{name}: error: {exc}', file=sys.stderr)
        rc = 1
    except KeyboardInterrupt:
        pass
    finally:
        stop.set()
        if node is not None:
            stop_node_threads([node])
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
