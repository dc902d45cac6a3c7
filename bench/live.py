#!/usr/bin/env python3
"""Load benchmark of the live nodes: G1 (29 joints) joint states at 1 kHz, composed launcher.

Starts ``gauge-ros launch estimator --urdf g1 --composed`` (shape_estimator + gauge + planner,
one process, one executor) as a child process, then publishes sensor_msgs/JointState for the
29 joints of example-robot-data's G1 at ``--rate`` Hz (default 1000) for ``--duration`` s
(default 60), stamped with the system clock just before publishing, and records every
``gauge/attitude`` that comes back.  Prints

* dropped messages: joint states sent minus attitudes received (after the warm-up);
* latency from the joint_states stamp to the gauge/attitude receipt: p50, p99, max;
* CPU use of the launcher process and of this publisher process (% of one core);
* the publisher's own timing (late ticks), so a slow publisher is not blamed on the nodes.

Target (issue 4): zero dropped messages and p99 < 2 ms on a 2-core machine.  Everything runs in
an isolated ROS environment (LOCALHOST discovery, own domain id, temporary log dir).

  .venv/bin/python bench/live.py                 # 60 s
  .venv/bin/python bench/live.py --duration 10   # shorter
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import subprocess
import sys
import threading
import time
import warnings

warnings.filterwarnings('ignore', category=DeprecationWarning)


def cpu_seconds(pid: int) -> float:
    """utime + stime of a process (and its reaped children) in seconds, from /proc."""
    with open(f'/proc/{pid}/stat') as f:
        fields = f.read().rsplit(')', 1)[1].split()
    ticks = os.sysconf('SC_CLK_TCK')
    return (int(fields[11]) + int(fields[12])) / ticks


def percentile(sorted_vals, p):
    if not sorted_vals:
        return math.nan
    k = (len(sorted_vals) - 1) * p / 100.0
    lo, hi = int(math.floor(k)), int(math.ceil(k))
    return sorted_vals[lo] + (sorted_vals[hi] - sorted_vals[lo]) * (k - lo)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        '--duration', type=float, default=60.0, help='seconds of publishing (default 60)'
    )
    ap.add_argument(
        '--rate', type=float, default=1000.0, help='joint_states rate in Hz (default 1000)'
    )
    ap.add_argument('--robot', default='g1', help='robot (default g1, 29 joints)')
    ap.add_argument('--warmup', type=float, default=2.0, help='seconds published before measuring')
    ap.add_argument(
        '--executor',
        choices=('single', 'multi', 'events'),
        default='events',
        help='executor of the composed launcher (default events, as gauge-ros launch)',
    )
    ap.add_argument('--no-planner', action='store_true', help='launch without the planner node')
    ap.add_argument(
        '--no-parameter-services',
        action='store_true',
        help='launch the nodes without parameter services',
    )
    ap.add_argument(
        '--set',
        action='append',
        default=[],
        metavar='NODE.PARAM=VALUE',
        help='passed to the launcher, e.g. gauge.aux_rate=100 (repeatable)',
    )
    args = ap.parse_args(argv)

    from gauge_ros.rosenv import isolated_env

    with isolated_env(prefix='gauge_ros_bench_') as env:
        print(
            f'bench/live.py: ROS_AUTOMATIC_DISCOVERY_RANGE={env["ROS_AUTOMATIC_DISCOVERY_RANGE"]} '
            f'ROS_DOMAIN_ID={env["ROS_DOMAIN_ID"]}',
            flush=True,
        )
        return run(args)


def run(args) -> int:
    import numpy as np
    import rclpy
    from geometry_msgs.msg import QuaternionStamped
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import JointState

    from gauge_ros.io.qos import sensor_qos
    from gauge_ros.model import FreeFloatingModel
    from gauge_ros.nodes.convert import ns_to_stamp, stamp_to_ns

    model = FreeFloatingModel.from_robot(args.robot)
    names = list(model.joint_names)
    n = len(names)
    cmd = [
        sys.executable,
        '-m',
        'gauge_ros.cli',
        'launch',
        'estimator',
        '--urdf',
        args.robot,
        '--composed',
        '--executor',
        args.executor,
    ]
    if args.no_planner:
        cmd.append('--no-planner')
    for item in args.set:
        cmd += ['--set', item]
    if args.no_parameter_services:
        cmd.append('--no-parameter-services')
    log = []
    launcher = subprocess.Popen(
        cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True
    )
    reader = threading.Thread(
        target=lambda: [log.append(ln.rstrip()) for ln in launcher.stdout], daemon=True
    )
    reader.start()

    rclpy.init()
    node = rclpy.create_node('gauge_ros_bench')
    pub = node.create_publisher(JointState, 'joint_states', sensor_qos())
    received = {}  # stamp ns -> receipt ns

    def on_att(m):
        now = time.time_ns()  # receipt time first: the conversion is not latency
        received[stamp_to_ns(m.header.stamp)] = now

    node.create_subscription(QuaternionStamped, 'gauge/attitude', on_att, sensor_qos())
    ex = SingleThreadedExecutor()
    ex.add_node(node)

    def _spin():
        try:
            ex.spin()
        except Exception:
            pass

    spin = threading.Thread(target=_spin, daemon=True)
    spin.start()
    rc = 0
    try:
        # wait for the launcher: subscription matched and a first attitude back
        deadline = time.monotonic() + 60
        while pub.get_subscription_count() < 2 and time.monotonic() < deadline:  # estimator + gauge
            time.sleep(0.05)
        probe = JointState(name=names, position=model.neutral().tolist(), velocity=[0.0] * n)
        while not received and time.monotonic() < deadline:
            probe.header.stamp = node.get_clock().now().to_msg()
            pub.publish(probe)
            time.sleep(0.1)
        if not received:
            print('launcher did not answer:\n' + '\n'.join(log[-30:]), file=sys.stderr)
            return 1
        time.sleep(0.5)
        received.clear()

        # the load: every joint on its own sinusoid (positions + velocities), at args.rate Hz
        period = 1.0 / args.rate
        freqs = 0.2 + 0.8 * np.arange(n) / n
        amp = 0.2
        lo, hi = model.lower, model.upper
        mid = np.where(np.isfinite(lo) & np.isfinite(hi), 0.5 * (lo + hi), 0.0)
        total = args.warmup + args.duration
        sent = []  # stamps of the measured window
        late = 0
        msg = JointState(name=names)
        t_start = time.monotonic()
        k = 0
        cpu0 = cpu1 = None
        wall0 = wall1 = None
        while True:
            target = t_start + k * period
            now = time.monotonic()
            if now >= t_start + total:
                break
            if target > now:
                time.sleep(max(0.0, target - now - 0.0002))
                while time.monotonic() < target:
                    pass
            elif now - target > period:
                late += 1
            tt = k * period
            ph = 2 * math.pi * freqs * tt
            msg.position = (mid + amp * np.sin(ph)).tolist()
            msg.velocity = (amp * 2 * math.pi * freqs * np.cos(ph)).tolist()
            ns = time.time_ns()
            ns_to_stamp(ns, msg.header.stamp)
            pub.publish(msg)
            if tt >= args.warmup:
                if cpu0 is None:
                    cpu0 = (cpu_seconds(launcher.pid), time.process_time())
                    wall0 = time.monotonic()
                sent.append(ns)
            k += 1
        cpu1 = (cpu_seconds(launcher.pid), time.process_time())
        wall1 = time.monotonic()
        time.sleep(1.0)  # let the last attitudes arrive

        lat = sorted((received[s] - s) * 1e-6 for s in sent if s in received)
        dropped = len(sent) - len(lat)
        span = wall1 - wall0
        cpu_launch = 100.0 * (cpu1[0] - cpu0[0]) / span
        cpu_bench = 100.0 * (cpu1[1] - cpu0[1]) / span
        print(
            f'robot {args.robot}: {n} joints, {args.rate:g} Hz for {args.duration:g} s '
            f'(after {args.warmup:g} s warm-up), composed launcher, {args.executor} executor'
            + (', planner off' if args.no_planner else '')
            + (', no parameter services' if args.no_parameter_services else '')
            + ''.join(f', {x}' for x in args.set)
        )
        print(
            f'  joint_states sent:     {len(sent)}  (publisher late ticks > 1 period: {late}; '
            f'achieved {len(sent) / span:.1f} Hz)'
        )
        print(f'  gauge/attitude back:   {len(lat)}')
        print(f'  dropped:               {dropped}  ({100.0 * dropped / max(1, len(sent)):.3f} %)')
        if lat:
            print(
                f'  latency stamp->receipt: p50 {percentile(lat, 50):.3f} ms, '
                f'p99 {percentile(lat, 99):.3f} ms, max {lat[-1]:.3f} ms'
            )
            over = sum(1 for x in lat if x > 2.0)
            print(f'  samples over 2 ms:      {over} ({100.0 * over / len(lat):.2f} %)')
        print(
            f'  CPU: launcher {cpu_launch:.1f} % of one core, '
            f'publisher/receiver {cpu_bench:.1f} %, '
            f'{os.cpu_count()} cores; load average {os.getloadavg()[0]:.2f}'
        )
        target_ok = dropped == 0 and lat and percentile(lat, 99) < 2.0
        print(f'  target (0 dropped, p99 < 2 ms): {"met" if target_ok else "NOT met"}')
    finally:
        ex.shutdown()
        spin.join(2.0)
        node.destroy_node()
        rclpy.try_shutdown()
        if launcher.poll() is None:
            launcher.send_signal(signal.SIGINT)
        try:
            lrc = launcher.wait(20)
        except subprocess.TimeoutExpired:
            launcher.kill()
            lrc = launcher.wait()
        if lrc not in (0, -signal.SIGINT):
            print(f'launcher exit code {lrc}:\n' + '\n'.join(log[-20:]), file=sys.stderr)
            rc = 1
    return rc


if __name__ == '__main__':
    sys.exit(main())
