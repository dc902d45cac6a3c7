"""``--out``: a new bag with every input message plus the recomputed ``/replay/*`` topics."""

from __future__ import annotations

import struct
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from gauge_ros.io import BagWriter, open_bag
from gauge_ros.io import qos as qosmod
from gauge_ros.io.serde import message_class, serialize

from .result import ReplayResult

REPLAY_PREFIX = '/replay'
ATTITUDE_TOPIC = REPLAY_PREFIX + '/gauge/attitude'
OMEGA_TOPIC = REPLAY_PREFIX + '/gauge/omega'
STATE_TOPIC = REPLAY_PREFIX + '/gauge_state'
GAUGE_STATE = 'gauge_ros_interfaces/msg/GaugeState'


def _stamped_cdr(stamp_ns: int, frame: str, values: Sequence[float]) -> bytes:
    """CDR of a std_msgs/Header + n float64 (QuaternionStamped, Vector3Stamped)."""
    fb = frame.encode() + b'\x00'
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    head = b'\x00\x01\x00\x00' + struct.pack('<iII', sec, nsec, len(fb)) + fb
    pad = (-(len(head) - 4)) % 8
    return head + b'\x00' * pad + struct.pack(f'<{len(values)}d', *values)


class _StateWriter:
    """GaugeState CDR per sample: attitude, Omega, omega, L, kinetic terms, I^S condition."""

    def __init__(self, result: ReplayResult) -> None:
        self.r = result
        self.msg: Any = message_class(GAUGE_STATE)()
        self.msg.reference_frame = result.reference_frame
        self.msg.joint_names = list(result.joint_names)
        L = result.angular_momentum
        self.msg.angular_momentum.x, self.msg.angular_momentum.y, self.msg.angular_momentum.z = map(
            float, L
        )
        self.msg.conserved_quantity = float(L @ L)
        self.cond = np.linalg.cond(result.locked_inertia)

    def cdr(self, k: int) -> bytes:
        m, r = self.msg, self.r
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(int(r.stamp_ns[k]), 1_000_000_000)
        m.omega_gauge.x, m.omega_gauge.y, m.omega_gauge.z = map(float, r.Omega[k])
        m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z = map(float, r.omega[k])
        qw, qx, qy, qz = map(float, r.quaternion[k])
        m.attitude.w, m.attitude.x, m.attitude.y, m.attitude.z = qw, qx, qy, qz
        I = r.locked_inertia[k]
        w = r.omega[k]
        m.kinetic_rotational = float(0.5 * w @ I @ w)
        m.kinetic_cross = float(w @ I @ r.Omega[k])
        m.inertia_condition = float(self.cond[k])
        data: bytes = serialize(m)
        return data


def write_bag(
    result: ReplayResult, bag: str | Path, out: str | Path, with_state: bool = True
) -> int:
    """A new bag: every input message as recorded, plus the recomputed topics
    ``/replay/gauge/attitude`` (QuaternionStamped), ``/replay/gauge/omega`` (Vector3Stamped:
    Omega) and ``/replay/gauge_state`` (GaugeState: attitude, Omega, omega, L, I^S condition),
    each at the log time of its joint-state message.  Returns the number of messages written."""
    reader = open_bag(bag)
    n = 0
    try:
        with BagWriter(out) as w:
            for name, info in reader.topics.items():
                w.add_topic(
                    name,
                    info.type or 'std_msgs/msg/String',
                    qos_profiles=info.offered_qos_profiles,
                    message_definition=info.message_definition,
                    type_hash=info.type_description_hash,
                    serialization_format=info.serialization_format,
                )
            offer = [qosmod.default_profile()]
            att, om, st = ATTITUDE_TOPIC, OMEGA_TOPIC, STATE_TOPIC
            w.add_topic(att, 'geometry_msgs/msg/QuaternionStamped', qos_profiles=offer)
            w.add_topic(om, 'geometry_msgs/msg/Vector3Stamped', qos_profiles=offer)
            if with_state:
                w.add_topic(st, GAUGE_STATE, qos_profiles=offer)
            # merge the recomputed stream into the recorded one by log time
            k, N = 0, result.n_samples
            logs = result.log_ns
            state = _StateWriter(result) if with_state else None

            def emit(upto: int) -> None:
                nonlocal k, n
                while k < N and logs[k] <= upto:
                    qw, qx, qy, qz = result.quaternion[k]
                    w.write(
                        att,
                        _stamped_cdr(result.stamp_ns[k], 'world', (qx, qy, qz, qw)),
                        int(logs[k]),
                    )
                    w.write(
                        om,
                        _stamped_cdr(result.stamp_ns[k], result.reference_frame, result.Omega[k]),
                        int(logs[k]),
                    )
                    if state is not None:
                        w.write(st, state.cdr(k), int(logs[k]))
                    n += 3 if state is not None else 2
                    k += 1

            for batch in reader.batches():
                for rec in batch:
                    emit(rec.log_time - 1)
                    w.write(rec.topic, rec.data, rec.log_time, rec.publish_time)
                    n += 1
            emit(int(np.iinfo(np.int64).max))
    finally:
        reader.close()
    return n
