"""``/diagnostics`` of a gauge_ros node, by diagnostic_updater's conventions.

:class:`Diagnostics` publishes diagnostic_msgs/DiagnosticArray with one DiagnosticStatus per
task, named ``<node>: <task>`` (``node.get_name()``, as diagnostic_updater names them) and
carrying a ``hardware_id`` (the robot's name from its URDF once a model is built):

* ``<node>: status`` -- good messages, bad messages per kind (``bad.<kind>``, ``last.<kind>``),
  the input rate and named values (the model, the condition number of the locked inertia
  ``I^S``: ``Omega = (I^S)^-1 L^S`` is only as good as it, paper eq. (15));
* ``<node>: <input> topic status`` (nodes with a sampled input: shape_estimator, gauge) --
  diagnostic_updater's TopicDiagnostic: a frequency check (WARN ``Frequency too low.`` when
  the rate over the last report period is below ``expected_rate * (1 - rate_tolerance)``),
  a stamp-lag check (WARN ``Timestamps too late.`` when ``now - stamp`` exceeds
  ``max_stamp_lag``, ``Timestamps too early.`` when a stamp is ahead of the clock by more than
  that), and a gap check: the attitude integral (eq. (31), ``dR/dt = R [omega]x``) bridges
  a gap between two samples by interpolation, so a gap above ``max_gap`` is a WARN.

:func:`parse_diagnostics` reads an array back (tests, tools).  Nothing here raises out of a
callback.
"""

from __future__ import annotations

import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node
from rclpy.timer import Timer

from gauge_ros.io.qos import create_quiet_publisher
from gauge_ros.nodes.params import ParamSpec, declare, declare_table

OK, WARN, ERROR = 0, 1, 2
_LAG_EVERY = 8  # the stamp lag is measured on every 8th sample (a clock read costs ~10 us)


class Diagnostics:
    """Bad-message counts, input checks and named values of one node on ``/diagnostics``.

    ``bad(kind, detail)`` counts a rejected message (and logs the first of each kind, then
    every ``log_every``-th); ``tick()`` counts a good one; ``sample(t_ns)`` counts a good
    input sample stamped ``t_ns`` (rate, lag and gap checks); ``set(key, value)`` adds a value
    to the report.  ``publish()`` runs from a timer every ``diagnostics_period`` seconds and
    on the first bad message of a new kind.  ``input_topic``: name of the sampled input (adds
    its topic status task and the parameters ``expected_rate``, ``rate_tolerance``,
    ``max_stamp_lag``, ``max_gap``).
    """

    def __init__(
        self,
        node: Node,
        name: str | None = None,
        hardware_id: str = '',
        log_every: int = 1000,
        input_topic: str | None = None,
    ):
        self.node = node
        self.name = name or f'{node.get_name()}: status'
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
        self.timer: Timer | None = None
        self._set_period(
            declare(
                node,
                'diagnostics_period',
                1.0,
                'seconds between /diagnostics reports (0 = off)',
                range=(0.0, 3600.0),
                on_change=self._set_period,
            )
        )
        self.input = None if input_topic is None else InputCheck(self, input_topic)

    def _set_period(self, period: float) -> None:
        if self.timer is not None:
            self.timer.cancel()
            self.node.destroy_timer(self.timer)
            self.timer = None
        self.period = float(period)
        if self.period > 0:
            self.timer = self.node.create_timer(self.period, self.publish)

    # counting -------------------------------------------------------------------------------
    def tick(self) -> None:
        """Count a good message (no input checks)."""
        self.good += 1

    def sample(self, t_ns: int) -> None:
        """A good input sample stamped ``t_ns`` (the per-sample path: a few comparisons)."""
        self.good += 1
        inp = self.input
        if inp is None:
            return
        last = inp.last_ns
        inp.last_ns = t_ns
        if last is not None:
            gap = t_ns - last
            if gap > inp.gap_max_ns:
                inp.gap_max_ns = gap
            if inp.max_gap_ns and gap > inp.max_gap_ns:
                inp.gaps += 1
        if self.good % _LAG_EVERY == 0:
            inp.lag(t_ns)

    def bad(self, kind: str, detail: str = '') -> None:
        """Count a rejected message of ``kind``; log the first and every ``log_every``-th;
        the first of a new kind is reported at once."""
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

    def set(self, key: str, value: Any) -> None:
        """A named value of the report (a float with 6 significant digits)."""
        if isinstance(value, float):
            value = f'{value:.6g}'
        self.values[key] = str(value)

    @property
    def total_bad(self) -> int:
        """Bad messages of every kind."""
        return sum(self.counts.values())

    def rate(self) -> float:
        """Good messages per second (wall clock) since the previous call."""
        now, n = time.monotonic(), self.good
        t0, n0 = self._rate_mark
        if now - t0 > 1e-3:
            self._rate = (n - n0) / (now - t0)
            self._rate_mark = (now, n)
        return self._rate

    # report -----------------------------------------------------------------------------------
    def status(self) -> DiagnosticStatus:
        """The ``<node>: status`` task: WARN while waiting or after new bad messages."""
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
        """Publish the report on /diagnostics (nothing when the context is shutting down)."""
        try:
            arr = self._array_type()
            arr.header.stamp = self.node.get_clock().now().to_msg()
            arr.status = [self.status()]
            if self.input is not None:
                arr.status.append(self.input.status())
            self.pub.publish(arr)
        except Exception:  # context shutting down: nothing to report to
            pass


def input_check_params(topic: str) -> tuple[ParamSpec, ...]:
    """The parameters of the input checks of ``topic`` (live, set on the :class:`InputCheck`)."""
    return (
        ParamSpec(
            'expected_rate',
            0.0,
            f'Hz: {topic} slower than expected_rate * (1 - rate_tolerance) is a WARN (0 = off)',
            range=(0.0, 1e6),
            attr='expected_rate',
        ),
        ParamSpec(
            'rate_tolerance',
            0.1,
            'relative tolerance of the frequency check',
            range=(0.0, 1.0),
            attr='rate_tolerance',
        ),
        ParamSpec(
            'max_stamp_lag',
            0.5,
            f's: a {topic} stamp further than this behind (or ahead of) the node clock is a '
            'WARN (0 = off)',
            range=(0.0, 3600.0),
            attr='max_stamp_lag',
        ),
        ParamSpec(
            'max_gap',
            0.1,
            f's: a gap between two {topic} stamps above this is a WARN (the attitude '
            'integral bridges it by interpolation; 0 = off)',
            range=(0.0, 3600.0),
            on_change='_set_gap',
        ),
    )


class InputCheck:
    """diagnostic_updater's TopicDiagnostic (FrequencyStatus + TimeStampStatus) for the
    sampled input of a node, plus a stamp-gap check; reported as ``<node>: <topic> topic
    status``.  Rates and lags are on the node clock (sim time under ``use_sim_time``)."""

    expected_rate: float  # set from input_check_params
    rate_tolerance: float
    max_stamp_lag: float

    def __init__(self, diag: Diagnostics, topic: str) -> None:
        node = diag.node
        self.diag = diag
        self.node = node
        self.name = f'{node.get_name()}: {topic} topic status'
        self.last_ns: int | None = None
        self.gap_max_ns = 0
        self.gaps = 0
        self.gaps_total = 0
        self.lag_min: float | None = None
        self.lag_max: float | None = None
        self.late = 0
        self.early = 0
        self._mark: tuple[int, int] | None = None  # (node clock ns, samples) at the last report
        self.max_gap_ns = 0
        p = declare_table(node, input_check_params(topic), target=self)
        self._set_gap(p['max_gap'])

    def _set_gap(self, value: float) -> None:
        self.max_gap = float(value)
        self.max_gap_ns = int(round(self.max_gap * 1e9))

    def lag(self, t_ns: int) -> None:
        """Record the stamp lag ``now - t_ns`` (node clock) for the next report."""
        lag = (self.node.get_clock().now().nanoseconds - t_ns) * 1e-9
        if self.lag_min is None or lag < self.lag_min:
            self.lag_min = lag
        if self.lag_max is None or lag > self.lag_max:
            self.lag_max = lag

    def status(self) -> DiagnosticStatus:
        """The ``<node>: <topic> topic status`` task (frequency, stamp lag, gaps)."""
        st = DiagnosticStatus()
        st.name = self.name
        st.hardware_id = self.diag.hardware_id
        now = self.node.get_clock().now().nanoseconds
        n = self.diag.good
        level, messages, kv = OK, [], []
        # frequency (FrequencyStatus)
        mark, self._mark = self._mark, (now, n)
        if mark is not None and now > mark[0]:
            events, window = n - mark[1], (now - mark[0]) * 1e-9
            freq = events / window
            kv += [
                ('Events in window', str(events)),
                ('Events since startup', str(n)),
                ('Duration of window (s)', f'{window:.6f}'),
                ('Actual frequency (Hz)', f'{freq:.6f}'),
            ]
            if self.expected_rate > 0:
                low = self.expected_rate * (1.0 - self.rate_tolerance)
                kv += [
                    ('Target frequency (Hz)', f'{self.expected_rate:.6f}'),
                    ('Minimum acceptable frequency (Hz)', f'{low:.6f}'),
                ]
                if events == 0:
                    level, messages = WARN, ['No events recorded.']
                elif freq < low:
                    level, messages = WARN, ['Frequency too low.']
                else:
                    messages = ['Desired frequency met']
            else:
                messages = [f'{freq:.1f} Hz']
        # stamp lag (TimeStampStatus)
        lag_min, lag_max = self.lag_min, self.lag_max
        self.lag_min = self.lag_max = None
        if lag_min is not None and lag_max is not None:  # set together
            kv += [
                ('Earliest timestamp delay:', f'{lag_min:.6f}'),
                ('Latest timestamp delay:', f'{lag_max:.6f}'),
            ]
            if self.max_stamp_lag > 0:
                kv += [
                    ('Earliest acceptable timestamp delay:', f'{-self.max_stamp_lag:.6f}'),
                    ('Latest acceptable timestamp delay:', f'{self.max_stamp_lag:.6f}'),
                ]
                if lag_max > self.max_stamp_lag:
                    self.late += 1
                    level = max(level, WARN)
                    messages.append('Timestamps too late.')
                elif lag_min < -self.max_stamp_lag:
                    self.early += 1
                    level = max(level, WARN)
                    messages.append('Timestamps too early.')
                else:
                    messages.append('Timestamps are reasonable.')
            kv += [
                ('Late diagnostic update count:', str(self.late)),
                ('Early diagnostic update count:', str(self.early)),
            ]
        # gaps between stamps: the attitude integral bridges them
        gaps, gap_max = self.gaps, self.gap_max_ns * 1e-9
        self.gaps, self.gap_max_ns = 0, 0
        self.gaps_total += gaps
        kv += [
            ('Largest stamp gap (s)', f'{gap_max:.6f}'),
            ('Gaps over max_gap', str(gaps)),
            ('Gaps over max_gap since startup', str(self.gaps_total)),
        ]
        if gaps:
            level = max(level, WARN)
            messages.append(
                f'{gaps} stamp gaps over {self.max_gap:g} s (largest {gap_max:.3g} s): '
                'the attitude integral interpolates across them.'
            )
        st.level = bytes([level])
        st.message = ' '.join(messages) or 'No events recorded.'
        st.values = [KeyValue(key=k, value=v) for k, v in kv]
        return st


def parse_diagnostics(msg: DiagnosticArray, name_contains: str = '') -> dict[str, dict[str, str]]:
    """DiagnosticArray -> {status name: {key: value, 'level': .., 'message': ..,
    'hardware_id': ..}} (tests, tools)."""
    out = {}
    for st in msg.status:
        if name_contains and name_contains not in st.name:
            continue
        d = {kv.key: kv.value for kv in st.values}
        d['level'] = (
            int.from_bytes(st.level, 'little') if isinstance(st.level, bytes) else int(st.level)
        )
        d['message'] = st.message
        d['hardware_id'] = st.hardware_id
        out[st.name] = d
    return out
