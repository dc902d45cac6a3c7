"""``/diagnostics`` of a gauge_ros node: bad messages per kind, input rate, named values.

:class:`Diagnostics` publishes diagnostic_msgs/DiagnosticArray (one DiagnosticStatus per node);
:func:`parse_diagnostics` reads one back (tests, tools).  Values such as the condition number
of the locked inertia ``I^S`` (paper: ``Omega = (I^S)^-1 L^S`` is only as good as it) ride
along as key/value pairs.  Nothing here raises out of a callback.
"""

from __future__ import annotations

import time

from gauge_ros.io.qos import create_quiet_publisher
from gauge_ros.nodes.params import declare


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
