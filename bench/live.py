#!/usr/bin/env python3
"""Load benchmark of the live nodes: G1 (29 joints) joint states at 1 kHz, composed launcher.

Starts ``gauge-ros launch estimator --urdf g1 --composed`` (shape_estimator + gauge + planner,
one process, one executor) as a child process, then publishes sensor_msgs/JointState for the
29 joints of example-robot-data's G1 at ``--rate`` Hz (default 1000) for ``--duration`` s
(default 60), stamped with the system clock just before publishing, and records every
``gauge/attitude`` that comes back.  Prints

* dropped messages: joint states sent minus attitudes received (after the warm-up; the bench
  waits for a backlog to drain, so late is not counted as dropped);
* latency from the joint_states stamp to the gauge/attitude receipt: p50, p99, max;
* CPU use of the launcher process and of this publisher process (% of one core);
* the publisher's own timing (late ticks), so a slow publisher is not blamed on the nodes.

Target (issue 12 item 5): zero dropped messages and p99 < 2 ms on a 2-core machine.  Everything
runs in an isolated ROS environment (LOCALHOST discovery, own domain id, temporary log dir).

``--runs N --busy both`` runs N times idle and N times with one core kept busy (a spinning child
process), a fresh launcher each run, and ends with a table of p50/p99/max per run.
``--floor`` also times this process's own joint_states coming back (the measurement's floor:
on a loaded machine it alone can miss the target; the extra receive costs this process about
20 % of a core, which on 2 cores raises the measured tail too: leave it off for the table).
``--callbacks`` times the nodes' callbacks in this process instead (CPU time per sample; the
first ``--first`` samples of the fresh nodes too).
``--cold`` starts the stream cold (issue 22 item 7): no probe and no warm-up, the first
joint_states of the stream is the first the nodes get (the bench waits for a ``/diagnostics``
report of both nodes with their model built instead); the latency of the first ``--first``
samples (default 100) is printed beside the whole run's, in every mode.  ``--imu`` also
publishes sensor_msgs/Imu on ``imu`` at the joint rate, stamped like each joint sample, with
the gauge prediction ``omega = -Omega`` (eq. (35), L = 0) as its rate: the gauge node then fuses
(``imu_mode`` fuse, its default; the probe gets its gyro sample too, or the node would hold it
for ``imu_wait`` samples).  With ``--imu`` (or ``--baseline on``) a bare rclpy relay (below,
``--during-plan``) runs beside the launcher in the same run and its latency is printed beside
the gauge's (whole run and first ``--first``), with the target of issue 22 item 6: every
sample answered and p99 < max(2 ms, 1.5 x the relay's p99); ``--baseline off`` leaves it out.
``--during-plan`` (issue 23 item 1) calls ``plan_attitude`` (15 deg roll, 4 s) at sample 500,
velocity objective, then the effort objective, while the joint states go on, once with the
planner in its own process (the launcher's default) and once with ``--compose planner`` (in the
launcher's process, as before); a bare rclpy relay (a process that answers every joint state
with a QuaternionStamped of the same stamp) runs beside the launcher in the same run as the
baseline.  It prints p50/p99/max over the run and over each planning window; target: in the
windows p99 < max(2 ms, 1.5 x the relay's p99) and nothing dropped.
``--profile gc`` logs the launcher's garbage-collector pauses (gc.callbacks) and counts the
latency outliers that overlap one;
``--profile cprofile`` prints the launcher's top functions (main-thread CPU time).

  .venv/bin/python bench/live.py                             # 60 s
  .venv/bin/python bench/live.py --duration 15               # shorter
  .venv/bin/python bench/live.py --runs 3 --busy both        # the issue's table (6 x 60 s)
  .venv/bin/python bench/live.py --callbacks                 # the callbacks' CPU per sample
  .venv/bin/python bench/live.py --cold --duration 2 --runs 3 [--imu]  # the first samples
  .venv/bin/python bench/live.py --imu --runs 3 --duration 20           # fusion beside the relay
  .venv/bin/python bench/live.py --imu --robot solo12 --rate 500 --runs 3
  .venv/bin/python bench/live.py --during-plan               # latency while the planner plans
"""

from __future__ import annotations

import argparse
import bisect
import gc
import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
import warnings

import numpy as np

from gauge_ros.nodes.supervisor import _pdeathsig
from gauge_ros.rosenv import isolated_env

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


#: written into a temporary directory put first on the launcher's PYTHONPATH by ``--profile``:
#: Python imports ``sitecustomize`` at start-up, so the launcher is measured as it is, unchanged.
_PROFILE_HOOK = """
import atexit, gc, json, os, sys, time
_out = os.environ.get('GAUGE_ROS_BENCH_PROFILE_OUT')
_mode = os.environ.get('GAUGE_ROS_BENCH_PROFILE')
with open('/proc/self/cmdline', 'rb') as _f:
    _launcher = b'\\0launch\\0' in _f.read()
if _out and _launcher:
    if _mode == 'gc':
        _t = {}
        _pauses = []  # (end time_ns, duration ns, generation, collected)
        def _cb(phase, info):
            if phase == 'start':
                _t['s'] = time.perf_counter_ns()
            else:
                d = time.perf_counter_ns() - _t.get('s', time.perf_counter_ns())
                _pauses.append((time.time_ns(), d, info['generation'], info['collected']))
        gc.callbacks.append(_cb)
        def _dump():
            with open(_out, 'w') as f:
                json.dump({'pauses': _pauses, 'threshold': gc.get_threshold(),
                           'frozen': gc.get_freeze_count()}, f)
        atexit.register(_dump)
    elif _mode == 'cprofile':
        import cProfile, pstats
        _prof = cProfile.Profile(time.thread_time)  # CPU time: preemption is not cost
        _prof.enable()
        def _dump():
            _prof.disable()
            with open(_out, 'w') as f:
                pstats.Stats(_prof, stream=f).sort_stats('tottime').print_stats(25)
        atexit.register(_dump)
"""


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
    ap.add_argument(
        '--cold',
        action='store_true',
        help='no probe and no warm-up: the first joint_states measured is the first the nodes '
        'get (readiness from /diagnostics)',
    )
    ap.add_argument(
        '--first',
        type=int,
        default=100,
        help='the first N measured samples get their own p50/p99/max (default 100)',
    )
    ap.add_argument(
        '--imu',
        action='store_true',
        help='also publish sensor_msgs/Imu at the joint rate (gyro = -Omega, same stamps)',
    )
    ap.add_argument(
        '--baseline',
        choices=('auto', 'on', 'off'),
        default='auto',
        help='run a bare rclpy relay beside the launcher in the same run (the target\'s '
        'baseline: p99 < max(2 ms, 1.5 x the relay\'s p99)): auto (default: with --imu), on, off',
    )
    ap.add_argument('--runs', type=int, default=1, help='runs per condition (default 1)')
    ap.add_argument(
        '--busy',
        choices=('off', 'on', 'both'),
        default='off',
        help='keep one core busy with a spinning process: off (default), on, or both '
        '(--runs idle, then --runs busy)',
    )
    ap.add_argument(
        '--pacing',
        choices=('sleep', 'spin'),
        default='sleep',
        help='publisher timing: sleep to each tick (default) or sleep then spin the last 0.2 ms '
        '(holds the GIL, delaying the receiver thread)',
    )
    ap.add_argument(
        '--floor',
        action='store_true',
        help='also subscribe this process to its own joint_states: the latency of the '
        "publish/receive path without the launcher (the measurement's floor)",
    )
    ap.add_argument(
        '--callbacks',
        action='store_true',
        help="instead of the launcher: the CPU time (thread_time) of the shape estimator's and "
        "the gauge node's joint_states callbacks in this process, with and without subscribers "
        'to their outputs (no executor, no other process: steady on a loaded machine too)',
    )
    ap.add_argument(
        '--profile',
        choices=('off', 'gc', 'cprofile'),
        default='off',
        help="instrument the launcher: gc pauses (gc.callbacks) or cProfile's top functions",
    )
    ap.add_argument(
        '--during-plan',
        action='store_true',
        help='call plan_attitude (15 deg roll, 4 s) at sample 500 (velocity, then effort '
        'objective) with the planner separate (default) and composed (--compose planner), '
        'beside a bare rclpy relay: latency over the run and the planning windows',
    )
    ap.add_argument(
        '--objectives',
        nargs='+',
        choices=('velocity', 'effort'),
        default=['velocity', 'effort'],
        help='--during-plan: the plan calls, one after the other (default velocity effort)',
    )
    ap.add_argument(
        '--planner-modes',
        nargs='+',
        choices=('separate', 'composed'),
        default=['separate', 'composed'],
        help='--during-plan: where the planner runs (default separate composed)',
    )
    ap.add_argument('--relay', action='store_true', help=argparse.SUPPRESS)  # the baseline child
    args = ap.parse_args(argv)
    if args.relay:
        return relay_main()
    if args.runs < 1 or args.duration <= 0 or args.rate <= 0 or args.first < 1:
        print(
            'bench/live.py: error: --runs, --duration, --rate and --first must be positive',
            file=sys.stderr,
        )
        return 2
    if args.cold:
        args.warmup = 0.0
    args.with_relay = args.baseline == 'on' or (args.baseline == 'auto' and args.imu)

    if args.callbacks:
        with isolated_env(prefix='gauge_ros_bench_'):
            return callback_cpu(args)
    if args.during_plan:
        with isolated_env(prefix='gauge_ros_bench_') as env:
            print(
                f'bench/live.py --during-plan: ROS_AUTOMATIC_DISCOVERY_RANGE='
                f'{env["ROS_AUTOMATIC_DISCOVERY_RANGE"]} ROS_DOMAIN_ID={env["ROS_DOMAIN_ID"]}',
                flush=True,
            )
            return during_plan(args)
    conditions = {'off': [False], 'on': [True], 'both': [False, True]}[args.busy]
    results = []
    rc = 0
    with isolated_env(prefix='gauge_ros_bench_') as env:
        print(
            f'bench/live.py: ROS_AUTOMATIC_DISCOVERY_RANGE={env["ROS_AUTOMATIC_DISCOVERY_RANGE"]} '
            f'ROS_DOMAIN_ID={env["ROS_DOMAIN_ID"]}',
            flush=True,
        )
        for busy in conditions:
            for k in range(args.runs):
                print(f'--- run {k + 1}/{args.runs}, {"one core busy" if busy else "idle"}')
                res = run(args, busy)
                rc = rc or res.pop('rc')
                results.append(res)
    if len(results) > 1:
        print_table(args, results)
    return rc


def callback_cpu(args, n_samples: int = 3000, warmup: int = 300) -> int:
    """CPU per joint sample of the nodes' callbacks, called directly (no executor) on the same
    sinusoids as the live load; once with nobody subscribed to their outputs, once with a
    subscriber to shape_state, /tf and gauge/attitude (what a consumer of each pays for)."""
    import rclpy  # noqa: PLC0415 - start-up: ROS, model after the args
    from geometry_msgs.msg import QuaternionStamped  # noqa: PLC0415 - start-up: ROS, model after the args
    from rclpy.parameter import Parameter  # noqa: PLC0415 - start-up: ROS, model after the args
    from sensor_msgs.msg import Imu, JointState  # noqa: PLC0415 - start-up: ROS, model after the args
    from tf2_msgs.msg import TFMessage  # noqa: PLC0415 - start-up: ROS, model after the args

    from gauge_ros.io.qos import sensor_qos, tf_qos  # noqa: PLC0415 - start-up: ROS, model after the args
    from gauge_ros.model import FreeFloatingModel  # noqa: PLC0415 - start-up: ROS, model after the args
    from gauge_ros.nodes.convert import ns_to_stamp  # noqa: PLC0415 - start-up: ROS, model after the args
    from gauge_ros.nodes.gauge_node import GaugeNode  # noqa: PLC0415 - start-up: ROS, model after the args
    from gauge_ros.nodes.shape_estimator import ShapeEstimatorNode  # noqa: PLC0415 - start-up: ROS, model after the args
    from gauge_ros_interfaces.msg import ShapeState  # noqa: PLC0415 - start-up: ROS, model after the args

    model = FreeFloatingModel.from_robot(args.robot)
    names = list(model.joint_names)
    n = len(names)
    freqs = 0.2 + 0.8 * np.arange(n) / n
    period_ns = int(round(1e9 / args.rate))
    msgs = []
    imus = []  # --imu: the gyro the gauge predicts at L = 0 (eq. (35)), same stamps
    for k in range(n_samples):
        ph = 2 * math.pi * freqs * k * period_ns * 1e-9
        q, qd = 0.2 * np.sin(ph), 0.2 * 2 * math.pi * freqs * np.cos(ph)
        m = JointState(name=names, position=q.tolist())
        m.velocity = qd.tolist()
        ns_to_stamp(1_000_000_000 + k * period_ns, m.header.stamp)
        msgs.append(m)
        if args.imu:
            i = Imu()
            i.header.stamp = m.header.stamp
            w = i.angular_velocity
            w.x, w.y, w.z = (-model.gauge_terms(q, qd).Omega).tolist()
            imus.append(i)
    print(
        f'robot {args.robot}: {n} joints, {n_samples - warmup} samples at {args.rate:g} Hz '
        f'stamps (after {warmup}), callbacks called directly (CPU time per sample); the first '
        f'{args.first} samples of fresh nodes beside them'
        + (
            '; the gauge node also gets an imu sample before each (timed with it)'
            if args.imu
            else ''
        )
    )
    rclpy.init()
    try:
        for listened in (False, True):
            robot = [Parameter('urdf_path', value=args.robot)]
            est = ShapeEstimatorNode(parameter_overrides=robot)
            gauge = GaugeNode(parameter_overrides=robot + [Parameter('aux_rate', value=100.0)])
            other = rclpy.create_node('gauge_ros_bench_listener')
            if args.imu:  # the gauge node fuses once an imu publisher exists
                other.create_publisher(Imu, 'imu', sensor_qos())
                deadline = time.monotonic() + 20
                while gauge.count_publishers('imu') < 1 and time.monotonic() < deadline:
                    time.sleep(0.05)
            if listened:
                other.create_subscription(ShapeState, 'shape_state', lambda m: None, sensor_qos())
                other.create_subscription(TFMessage, '/tf', lambda m: None, tf_qos())
                other.create_subscription(
                    QuaternionStamped, 'gauge/attitude', lambda m: None, sensor_qos()
                )
                deadline = time.monotonic() + 20
                while (
                    time.monotonic() < deadline
                    and min(
                        est.pub.get_subscription_count(),
                        est.tf.pub.get_subscription_count(),
                        gauge.pub_att.get_subscription_count(),
                    )
                    < 1
                ):
                    time.sleep(0.05)
            for node in (est, gauge):
                cb = node._on_joint_states
                on_imu = gauge._on_imu if args.imu and node is gauge else None
                every = []  # from the node's very first sample
                for k, m in enumerate(msgs):
                    t = time.thread_time_ns()
                    if on_imu is not None:
                        on_imu(imus[k])
                    cb(m)
                    every.append((time.thread_time_ns() - t) * 1e-3)
                ts = sorted(every[warmup:])
                head = sorted(every[: args.first])
                print(
                    f'  {type(node).__name__:20s} {"subscribed" if listened else "unheard":10s} '
                    f'mean {sum(ts) / len(ts):7.1f} us, p50 {percentile(ts, 50):7.1f}, '
                    f'p99 {percentile(ts, 99):7.1f}, max {ts[-1]:7.1f} us; first {len(head)}: '
                    f'p50 {percentile(head, 50):7.1f}, p99 {percentile(head, 99):7.1f}, '
                    f'max {head[-1]:7.1f} us (first sample {every[0]:.1f} us)'
                )
            for node in (other, gauge, est):
                node.destroy_node()
    finally:
        rclpy.try_shutdown()
    return 0


def busy_core():
    """A child process that spins (one core kept busy) until killed."""
    return subprocess.Popen(
        [sys.executable, '-c', 'while True: pass'], start_new_session=True, preexec_fn=_pdeathsig
    )


def print_table(args, results) -> None:
    print(
        f'\nrobot {args.robot}, {args.rate:g} Hz, {args.duration:g} s per run, '
        f'{os.cpu_count()} cores ({", ".join(args.set) or "defaults"})'
    )
    start = 'cold start (the first samples are the nodes\' first)' if args.cold else 'after a probe'
    if args.warmup:
        start += f' and {args.warmup:g} s warm-up'
    print(start + (', imu at the joint rate' if args.imu else ', no imu'))
    floor = ' floor p99 ms |' if args.floor else ''
    relay = (
        ' relay dropped | relay p50 / p99 / max ms | relay first p99 ms |'
        if args.with_relay
        else ''
    )
    nf = args.first
    print(
        '| load | run | dropped | p50 ms | p99 ms | max ms | > 2 ms | '
        f'first {nf}: p50 ms | p99 ms | max ms | launcher CPU | load avg |' + relay + floor
    )
    print(
        '|---|---|---|---|---|---|---|---|---|---|---|---|'
        + ('---|---|---|' if relay else '')
        + ('---|' if floor else '')
    )
    for i, r in enumerate(results):
        print(
            f'| {"1 core busy" if r["busy"] else "idle"} | {i % args.runs + 1} | {r["dropped"]} | '
            f'{r["p50"]:.3f} | {r["p99"]:.3f} | {r["max"]:.3f} | {r["over"]} | '
            f'{r["first_p50"]:.3f} | {r["first_p99"]:.3f} | {r["first_max"]:.3f} | '
            f'{r["cpu_launcher"]:.0f} % | {r["load"]:.2f} |'
            + (
                f' {r["relay_dropped"]} | {r["relay_p50"]:.3f} / {r["relay_p99"]:.3f} / '
                f'{r["relay_max"]:.3f} | {r["relay_first_p99"]:.3f} |'
                if relay
                else ''
            )
            + (f' {r.get("floor_p99", math.nan):.3f} |' if floor else '')
        )
    met = all(r['dropped'] == 0 and r['p99'] < 2.0 for r in results)
    print(f'target (0 dropped, p99 < 2 ms) in every run: {"met" if met else "NOT met"}')
    met = all(r['first_p99'] < 2.0 for r in results)
    print(f'target (first {nf} samples p99 < 2 ms) in every run: {"met" if met else "NOT met"}')
    if relay:
        met = all(r['dropped'] == 0 and r['p99'] < _relay_target(r) for r in results)
        print(
            'target (0 dropped, p99 < max(2 ms, 1.5 x the relay p99 of the same run)) in every '
            f'run: {"met" if met else "NOT met"}'
        )


def _relay_target(r: dict) -> float:
    """The issue 22 item 6 bound on a run's p99 (ms): max(2 ms, 1.5 x the relay's p99)."""
    return max(2.0, 1.5 * r['relay_p99']) if math.isfinite(r['relay_p99']) else 2.0


def _profile_env(args, tmp: str) -> dict:
    env = dict(os.environ)
    if args.profile == 'off':
        return env
    with open(os.path.join(tmp, 'sitecustomize.py'), 'w') as f:
        f.write(_PROFILE_HOOK)
    env['PYTHONPATH'] = tmp + os.pathsep + env.get('PYTHONPATH', '')
    env['GAUGE_ROS_BENCH_PROFILE'] = args.profile
    env['GAUGE_ROS_BENCH_PROFILE_OUT'] = os.path.join(tmp, 'profile.out')
    return env


def _report_profile(args, tmp: str, sent, received) -> None:
    out = os.path.join(tmp, 'profile.out')
    if args.profile == 'off':
        return
    if not os.path.exists(out):
        print('  profile: the launcher wrote no profile (did it exit cleanly?)')
        return
    if args.profile == 'cprofile':
        print('  launcher cProfile (main thread CPU time, by own time):')
        with open(out) as f:
            print('    ' + '\n    '.join(f.read().splitlines()[:45]))
        return

    with open(out) as f:
        data = json.load(f)
    t0, t1 = sent[0], sent[-1]
    pauses = [p for p in data['pauses'] if t0 <= p[0] <= t1 + 50_000_000]
    span = (t1 - t0) * 1e-9
    for gen in (0, 1, 2):
        d = sorted(p[1] * 1e-6 for p in pauses if p[2] == gen)
        if d:
            print(
                f'  gc gen {gen}: {len(d)} pauses ({len(d) / span:.1f}/s), '
                f'median {percentile(d, 50):.3f} ms, max {d[-1]:.3f} ms'
            )
        else:
            print(f'  gc gen {gen}: no pauses')
    # outliers (> 2 ms) whose latency window [stamp, receipt] contains the end of a gc pause
    ends = sorted(p[0] for p in pauses if p[1] > 200_000)

    outliers = [(s, received[s]) for s in sent if s in received and received[s] - s > 2_000_000]
    hit = sum(1 for s, r in outliers if bisect.bisect_left(ends, s) < bisect.bisect_right(ends, r))
    print(
        f'  gc: threshold {tuple(data["threshold"])}, {data["frozen"]} objects frozen; '
        f'{hit} of {len(outliers)} samples over 2 ms overlap a gc pause > 0.2 ms'
    )


def _stop_child(proc, what, log, timeout) -> bool:
    """SIGINT ``proc`` (killed after ``timeout`` s); False, with its last log lines on stderr,
    when it exits with another code than 0 or -SIGINT."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
    try:
        rc = proc.wait(timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        rc = proc.wait()
    if rc not in (0, -signal.SIGINT):
        print(f'{what} exit code {rc}:\n' + '\n'.join(log[-20:]), file=sys.stderr)
        return False
    return True


def launcher_cmd(args, extra=()) -> list[str]:
    """``gauge-ros launch estimator --urdf ROBOT --composed ...`` as the bench starts it."""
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
        *extra,
    ]
    if args.no_planner:
        cmd.append('--no-planner')
    for item in args.set:
        cmd += ['--set', item]
    if args.no_parameter_services:
        cmd.append('--no-parameter-services')
    return cmd


def run(args, busy: bool) -> dict:
    with tempfile.TemporaryDirectory(prefix='gauge_ros_bench_prof_') as tmp:
        hog = busy_core() if busy else None
        try:
            return _run(args, busy, tmp)
        finally:
            if hog is not None:
                hog.kill()
                hog.wait()


def _run(args, busy: bool, tmp: str) -> dict:
    import rclpy  # noqa: PLC0415 - start-up: ROS, model after the args
    from diagnostic_msgs.msg import DiagnosticArray  # noqa: PLC0415 - start-up: ROS, model after the args
    from geometry_msgs.msg import QuaternionStamped  # noqa: PLC0415 - start-up: ROS, model after the args
    from rclpy.executors import SingleThreadedExecutor  # noqa: PLC0415 - start-up: ROS, model after the args
    from sensor_msgs.msg import Imu, JointState  # noqa: PLC0415 - start-up: ROS, model after the args

    from gauge_ros.io.qos import sensor_qos  # noqa: PLC0415 - start-up: ROS, model after the args
    from gauge_ros.model import FreeFloatingModel  # noqa: PLC0415 - start-up: ROS, model after the args
    from gauge_ros.nodes.convert import ns_to_stamp, stamp_to_ns  # noqa: PLC0415 - start-up: ROS, model after the args
    from gauge_ros.nodes.diagnostics import parse_diagnostics  # noqa: PLC0415 - start-up: ROS, model after the args

    model = FreeFloatingModel.from_robot(args.robot)
    names = list(model.joint_names)
    n = len(names)
    cmd = launcher_cmd(args)
    log = []

    # SIGTERM to the launcher when this process dies (a bench killed with SIGKILL left its
    # launcher running on the domain id it had released, where the next test session met it)
    launcher = subprocess.Popen(
        cmd,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
        env=_profile_env(args, tmp),
        preexec_fn=_pdeathsig,
    )
    reader = threading.Thread(
        target=lambda: [log.append(ln.rstrip()) for ln in launcher.stdout], daemon=True
    )
    reader.start()
    relay = None
    if args.with_relay:  # the baseline: a bare rclpy relay in its own process (relay_main)
        relay = subprocess.Popen(
            [sys.executable, os.path.abspath(__file__), '--relay'],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            start_new_session=True,
            preexec_fn=_pdeathsig,
        )
        threading.Thread(
            target=lambda: [log.append(ln.rstrip()) for ln in relay.stdout], daemon=True
        ).start()

    rclpy.init()
    node = rclpy.create_node('gauge_ros_bench')
    pub = node.create_publisher(JointState, 'joint_states', sensor_qos())
    received = {}  # stamp ns -> receipt ns

    def on_att(m):
        now = time.time_ns()  # receipt time first: the conversion is not latency
        received[stamp_to_ns(m.header.stamp)] = now

    node.create_subscription(QuaternionStamped, 'gauge/attitude', on_att, sensor_qos())
    relayed = {}  # the relay's answers: stamp ns -> receipt ns

    def on_relay(m):
        now = time.time_ns()
        relayed[stamp_to_ns(m.header.stamp)] = now

    relay_sub = None
    if relay is not None:
        relay_sub = node.create_subscription(QuaternionStamped, RELAY_TOPIC, on_relay, sensor_qos())
    imu_pub = node.create_publisher(Imu, 'imu', sensor_qos()) if args.imu else None
    ready: set[str] = set()  # --cold: the nodes whose /diagnostics report a built model

    last_diag: dict[str, dict] = {}  # the latest /diagnostics status of each node

    def on_diag(m):
        for name, d in parse_diagnostics(m).items():
            if 'model' in d:
                ready.add(name.split(':', 1)[0])
            last_diag[name] = d

    if args.cold or args.imu:
        node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 10)
    echoed = {}  # --floor: stamp ns -> receipt ns of our own joint_states

    def on_js(m):
        now = time.time_ns()
        echoed[stamp_to_ns(m.header.stamp)] = now

    if args.floor:
        node.create_subscription(JointState, 'joint_states', on_js, sensor_qos())
    # (rclpy.experimental.EventsExecutor spinning in this thread delivered no gauge/attitude
    # here, kilted, and its shutdown then hung: the receiver stays on SingleThreadedExecutor)
    ex = SingleThreadedExecutor()
    ex.add_node(node)

    def _spin():
        try:
            ex.spin()
        except Exception:
            pass

    spin = threading.Thread(target=_spin, daemon=True)
    spin.start()
    res = {'rc': 0, 'busy': busy, 'dropped': -1, 'p50': math.nan, 'p99': math.nan}
    res.update({'max': math.nan, 'over': -1, 'cpu_launcher': math.nan, 'load': math.nan})
    res.update({'first_p50': math.nan, 'first_p99': math.nan, 'first_max': math.nan})
    res.update({'relay_dropped': -1, 'relay_p50': math.nan, 'relay_p99': math.nan})
    res.update({'relay_max': math.nan, 'relay_first_p99': math.nan})
    sent = []  # stamps of the measured window
    try:
        # wait for the launcher: subscription matched and a first attitude back
        deadline = time.monotonic() + 60
        readers = 2 + bool(args.floor) + (relay is not None)  # estimator + gauge (+ this
        # process, + the relay)
        while pub.get_subscription_count() < readers and time.monotonic() < deadline:
            time.sleep(0.05)
        if args.cold:  # no joint sample before the stream: the nodes' /diagnostics say ready
            while not {'gauge', 'shape_estimator'} <= ready and time.monotonic() < deadline:
                time.sleep(0.05)
            if not {'gauge', 'shape_estimator'} <= ready:
                print('launcher not ready:\n' + '\n'.join(log[-30:]), file=sys.stderr)
                res['rc'] = 1
                return res
        if relay_sub is not None:  # the relay's answers reach this process
            while relay_sub.get_publisher_count() < 1 and time.monotonic() < deadline:
                time.sleep(0.05)
        probe = JointState(name=names, position=model.neutral().tolist(), velocity=[0.0] * n)
        while (
            not args.cold
            and not (received and (relay is None or relayed))
            and time.monotonic() < deadline
        ):
            probe.header.stamp = node.get_clock().now().to_msg()
            if imu_pub is not None:  # its gyro sample (at rest: 0), or the node holds the
                probe_imu = Imu()  # probe until the first one sets L (imu_wait samples)
                probe_imu.header.stamp = probe.header.stamp
                imu_pub.publish(probe_imu)
            pub.publish(probe)
            time.sleep(0.1)
        if not args.cold and not (received and (relay is None or relayed)):
            print('launcher or relay did not answer:\n' + '\n'.join(log[-30:]), file=sys.stderr)
            res['rc'] = 1
            return res
        time.sleep(0.5)
        received.clear()
        echoed.clear()
        relayed.clear()

        # the load: every joint on its own sinusoid (positions + velocities), at args.rate Hz
        period = 1.0 / args.rate
        freqs = 0.2 + 0.8 * np.arange(n) / n
        amp = 0.2
        lo, hi = model.lower, model.upper
        mid = np.where(np.isfinite(lo) & np.isfinite(hi), 0.5 * (lo + hi), 0.0)
        total = args.warmup + args.duration
        late = 0
        msg = JointState(name=names)
        imu_msg = Imu()  # frame_id '': the gauge node takes the reference frame's axes
        gc.collect()
        gc.freeze()  # this process's start-up objects: no gc pause of the receiver scans them
        t_start = time.monotonic()
        k = 0
        cpu0 = cpu1 = None
        wall0 = wall1 = None
        spin_wait = args.pacing == 'spin'
        while True:
            target = t_start + k * period
            now = time.monotonic()
            if now >= t_start + total:
                break
            if target > now:
                if spin_wait:
                    time.sleep(max(0.0, target - now - 0.0002))
                    while time.monotonic() < target:
                        pass
                else:
                    time.sleep(target - now)
            elif now - target > period:
                late += 1
            tt = k * period
            ph = 2 * math.pi * freqs * tt
            qk = mid + amp * np.sin(ph)
            qdk = amp * 2 * math.pi * freqs * np.cos(ph)
            msg.position = qk.tolist()
            msg.velocity = qdk.tolist()
            if imu_pub is not None:  # the gyro the gauge predicts at L = 0 (eq. (35))
                w = imu_msg.angular_velocity
                w.x, w.y, w.z = (-model.gauge_terms(qk, qdk).Omega).tolist()
            ns = time.time_ns()
            ns_to_stamp(ns, msg.header.stamp)
            if imu_pub is not None:
                imu_msg.header.stamp = msg.header.stamp
                imu_pub.publish(imu_msg)
            pub.publish(msg)
            if tt >= args.warmup:
                if cpu0 is None:
                    cpu0 = (cpu_seconds(launcher.pid), time.process_time())
                    wall0 = time.monotonic()
                sent.append(ns)
            k += 1
        cpu1 = (cpu_seconds(launcher.pid), time.process_time())
        wall1 = time.monotonic()
        # let the last attitudes arrive: a backlog is late, not dropped (until 0.5 s without a
        # new one, at most 10 s)
        t_quiet, n_seen, t_end = time.monotonic(), -1, time.monotonic() + 10.0
        while time.monotonic() < t_end and time.monotonic() - t_quiet < 0.5:
            if len(received) != n_seen:
                n_seen, t_quiet = len(received), time.monotonic()
            time.sleep(0.05)

        lat = sorted((received[s] - s) * 1e-6 for s in sent if s in received)
        head = sent[: args.first]
        lat_first = sorted((received[s] - s) * 1e-6 for s in head if s in received)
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
            + (', one core kept busy' if busy else '')
            + (', imu at the joint rate' if args.imu else '')
            + (', cold start (no probe)' if args.cold else '')
        )
        print(
            f'  joint_states sent:     {len(sent)}  (publisher late ticks > 1 period: {late}; '
            f'achieved {len(sent) / span:.1f} Hz; pacing {args.pacing})'
        )
        print(f'  gauge/attitude back:   {len(lat)}')
        print(f'  dropped:               {dropped}  ({100.0 * dropped / max(1, len(sent)):.3f} %)')
        over = sum(1 for x in lat if x > 2.0)
        if lat:
            print(
                f'  latency stamp->receipt: p50 {percentile(lat, 50):.3f} ms, '
                f'p99 {percentile(lat, 99):.3f} ms, max {lat[-1]:.3f} ms'
            )
            print(f'  samples over 2 ms:      {over} ({100.0 * over / len(lat):.2f} %)')
        if lat_first:
            print(
                f'  first {len(head)} samples:      p50 {percentile(lat_first, 50):.3f} ms, '
                f'p99 {percentile(lat_first, 99):.3f} ms, max {lat_first[-1]:.3f} ms, '
                f'{len(head) - len(lat_first)} dropped'
            )
            res.update(
                first_p50=percentile(lat_first, 50),
                first_p99=percentile(lat_first, 99),
                first_max=lat_first[-1],
            )
        if relay is not None:
            rl = sorted((relayed[s] - s) * 1e-6 for s in sent if s in relayed)
            rl_first = sorted((relayed[s] - s) * 1e-6 for s in head if s in relayed)
            res['relay_dropped'] = len(sent) - len(rl)
            if rl:
                res.update(
                    relay_p50=percentile(rl, 50), relay_p99=percentile(rl, 99), relay_max=rl[-1]
                )
                print(
                    f'  bare relay (same run):  p50 {percentile(rl, 50):.3f} ms, '
                    f'p99 {percentile(rl, 99):.3f} ms, max {rl[-1]:.3f} ms, '
                    f'{res["relay_dropped"]} unanswered'
                )
            if rl_first:
                res['relay_first_p99'] = percentile(rl_first, 99)
                print(
                    f'  relay first {len(head)}:        p50 {percentile(rl_first, 50):.3f} ms, '
                    f'p99 {percentile(rl_first, 99):.3f} ms, max {rl_first[-1]:.3f} ms'
                )
        if args.floor:
            floor = sorted((echoed[s] - s) * 1e-6 for s in sent if s in echoed)
            if floor:
                print(
                    f'  floor (own joint_states back): p50 {percentile(floor, 50):.3f} ms, '
                    f'p99 {percentile(floor, 99):.3f} ms, max {floor[-1]:.3f} ms, '
                    f'{len(sent) - len(floor)} missing'
                )
                res['floor_p99'] = percentile(floor, 99)
        if args.imu:  # what the gauge node's imu stage did (its latest /diagnostics report)
            g = next(
                (d for k, d in last_diag.items() if k.startswith('gauge') and 'imu_mode' in d), {}
            )
            keys = ('imu_updates', 'imu_reordered', 'imu_skipped', 'imu_late', 'imu_rejected')
            bad = {k: v for k, v in g.items() if k.startswith(('bad', 'imu_too_late'))}
            print(
                '  gauge imu stage (last /diagnostics): '
                + ', '.join(f'{k.removeprefix("imu_")} {g.get(k, "?")}' for k in keys)
                + (f'; {bad}' if bad else '')
            )
        load = os.getloadavg()[0]
        print(
            f'  CPU: launcher {cpu_launch:.1f} % of one core, '
            f'publisher/receiver {cpu_bench:.1f} %, '
            f'{os.cpu_count()} cores; load average {load:.2f}'
        )
        target_ok = bool(dropped == 0 and lat and percentile(lat, 99) < 2.0)
        print(f'  target (0 dropped, p99 < 2 ms): {"met" if target_ok else "NOT met"}')
        res.update(dropped=dropped, over=over, cpu_launcher=cpu_launch, load=load)
        if lat:
            res.update(p50=percentile(lat, 50), p99=percentile(lat, 99), max=lat[-1])
        if relay is not None:
            bound = _relay_target(res)
            ok = bool(dropped == 0 and lat and res['p99'] < bound)
            print(
                f'  target (0 dropped, p99 < max(2 ms, 1.5 x relay p99) = {bound:.3f} ms): '
                f'{"met" if ok else "NOT met"}'
            )
    finally:
        gc.unfreeze()
        ex.shutdown()
        spin.join(2.0)
        node.destroy_node()
        rclpy.try_shutdown()
        if not _stop_child(launcher, 'launcher', log, 20):
            res['rc'] = 1
        if relay is not None and not _stop_child(relay, 'relay', log, 20):
            res['rc'] = 1
    if sent:
        _report_profile(args, tmp, sent, received)
    return res


RELAY_TOPIC = 'bench/relay'


def relay_main() -> int:
    """The baseline of ``--during-plan``: a bare rclpy node, in its own process on the executor
    our node processes use (EventsExecutor), that answers every joint_states with a
    QuaternionStamped of the same header on ``bench/relay`` (no model, no estimate)."""
    from geometry_msgs.msg import QuaternionStamped  # noqa: PLC0415 - start-up: ROS, after the args
    from rclpy.node import Node  # noqa: PLC0415 - start-up: ROS, after the args
    from sensor_msgs.msg import JointState  # noqa: PLC0415 - start-up: ROS, after the args

    from gauge_ros.io.qos import sensor_qos  # noqa: PLC0415 - start-up: ROS, after the args
    from gauge_ros.nodes.lifecycle import spin_node_main  # noqa: PLC0415 - start-up: ROS, after the args

    class Relay(Node):
        def __init__(self) -> None:
            super().__init__('bench_relay')
            self.pub = self.create_publisher(QuaternionStamped, RELAY_TOPIC, sensor_qos())
            self.out = QuaternionStamped()
            self.create_subscription(JointState, 'joint_states', self._on_js, sensor_qos())
            self.get_logger().info('relay ready')

        def _on_js(self, m) -> None:
            self.out.header = m.header
            self.pub.publish(self.out)

    return spin_node_main(Relay, [], name='bench_relay')


def _lat_stats(lat_ms) -> dict:
    lat = sorted(lat_ms)
    if not lat:
        return {'n': 0, 'p50': math.nan, 'p99': math.nan, 'max': math.nan}
    return {'n': len(lat), 'p50': percentile(lat, 50), 'p99': percentile(lat, 99), 'max': lat[-1]}


def during_plan(args) -> int:
    """``--during-plan``: each planner mode in turn, then the table."""
    rows = []
    rc = 0
    for mode in args.planner_modes:
        print(f'--- planner {mode}', flush=True)
        res = _run_during_plan(args, mode)
        rc = rc or res.pop('rc')
        rows.append(res)
    print(
        f'\nrobot {args.robot}, {args.rate:g} Hz, plan_attitude 15 deg roll, 4 s at sample 500 '
        f'({", ".join(args.objectives)}); {os.cpu_count()} cores, load average '
        f'{os.getloadavg()[0]:.2f}; latency stamp -> receipt, ms'
    )
    print(
        '| planner | window | plan s | samples | gauge dropped | gauge p50 / p99 / max | '
        'relay dropped | relay p50 / p99 / max | p99 target |'
    )
    print('|---|---|---|---|---|---|---|---|---|')
    met_all = True
    for r in rows:
        for w in r['windows']:
            g, b = w['gauge'], w['relay']
            bound = max(2.0, 1.5 * b['p99']) if b['n'] else 2.0
            met = bool(w['gauge_dropped'] == 0 and g['n'] and g['p99'] < bound)
            if w['name'] != 'whole run' and r['mode'] == 'separate':
                met_all = met_all and met
            plan_s = f'{w["plan_s"]:.3f}' if 'plan_s' in w else ''
            print(
                f'| {r["mode"]} | {w["name"]} | {plan_s} | {w["sent"]} | {w["gauge_dropped"]} | '
                f'{g["p50"]:.3f} / {g["p99"]:.3f} / {g["max"]:.3f} | {w["relay_dropped"]} | '
                f'{b["p50"]:.3f} / {b["p99"]:.3f} / {b["max"]:.3f} | '
                f'< {bound:.2f}: {"met" if met else "NOT met"} |'
            )
    if 'separate' in args.planner_modes:
        print(
            'target (planner separate, every planning window: 0 dropped, '
            f'p99 < max(2 ms, 1.5 x relay p99)): {"met" if met_all else "NOT met"}'
        )
    return rc


def _run_during_plan(args, mode: str) -> dict:
    import rclpy  # noqa: PLC0415 - start-up: ROS, model after the args
    from geometry_msgs.msg import QuaternionStamped  # noqa: PLC0415 - start-up: ROS, model after the args
    from rcl_interfaces.srv import SetParameters  # noqa: PLC0415 - start-up: ROS, model after the args
    from rclpy.executors import SingleThreadedExecutor  # noqa: PLC0415 - start-up: ROS, model after the args
    from rclpy.parameter import Parameter  # noqa: PLC0415 - start-up: ROS, model after the args
    from sensor_msgs.msg import JointState  # noqa: PLC0415 - start-up: ROS, model after the args

    from gauge_ros.gauge import so3  # noqa: PLC0415 - start-up: ROS, model after the args
    from gauge_ros.io.qos import sensor_qos  # noqa: PLC0415 - start-up: ROS, model after the args
    from gauge_ros.model import FreeFloatingModel  # noqa: PLC0415 - start-up: ROS, model after the args
    from gauge_ros.nodes.convert import ns_to_stamp, stamp_to_ns, wxyz_to_quat_msg  # noqa: PLC0415 - start-up: ROS, model after the args
    from gauge_ros_interfaces.srv import PlanAttitude  # noqa: PLC0415 - start-up: ROS, model after the args

    model = FreeFloatingModel.from_robot(args.robot)
    names = list(model.joint_names)
    n = len(names)
    extra = ['--compose', 'planner'] if mode == 'composed' else []
    log: list[str] = []

    def start(cmd):
        proc = subprocess.Popen(
            cmd,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            start_new_session=True,
            preexec_fn=_pdeathsig,
        )
        threading.Thread(
            target=lambda: [log.append(ln.rstrip()) for ln in proc.stdout], daemon=True
        ).start()
        return proc

    launcher = start(launcher_cmd(args, extra))
    relay = start([sys.executable, os.path.abspath(__file__), '--relay'])
    rclpy.init()
    node = rclpy.create_node('gauge_ros_bench')
    pub = node.create_publisher(JointState, 'joint_states', sensor_qos())
    got = {'gauge': {}, 'relay': {}}  # stamp ns -> receipt ns

    def recorder(d):
        def cb(m):
            now = time.time_ns()
            d[stamp_to_ns(m.header.stamp)] = now

        return cb

    node.create_subscription(
        QuaternionStamped, 'gauge/attitude', recorder(got['gauge']), sensor_qos()
    )
    node.create_subscription(QuaternionStamped, RELAY_TOPIC, recorder(got['relay']), sensor_qos())
    plan_cli = node.create_client(PlanAttitude, 'plan_attitude')
    param_cli = node.create_client(SetParameters, 'planner/set_parameters')
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    spin = threading.Thread(target=lambda: _spin_quiet(ex), daemon=True)
    spin.start()
    res = {'rc': 0, 'mode': mode, 'windows': []}
    sent: list[int] = []
    windows: list[dict] = []
    try:
        deadline = time.monotonic() + 90
        # estimator, gauge, planner and the relay read joint_states
        while pub.get_subscription_count() < 4 and time.monotonic() < deadline:
            time.sleep(0.05)
        ok = plan_cli.wait_for_service(timeout_sec=max(1.0, deadline - time.monotonic()))
        probe = JointState(name=names, position=model.neutral().tolist(), velocity=[0.0] * n)
        while (not got['gauge'] or not got['relay']) and time.monotonic() < deadline:
            probe.header.stamp = node.get_clock().now().to_msg()
            pub.publish(probe)
            time.sleep(0.1)
        if not (ok and got['gauge'] and got['relay']):
            print('launcher or relay did not answer:\n' + '\n'.join(log[-30:]), file=sys.stderr)
            res['rc'] = 1
            return res
        time.sleep(0.5)
        for d in got.values():
            d.clear()
        req = PlanAttitude.Request(duration=4.0, return_to_start=True)
        req.target_rotation = wxyz_to_quat_msg(
            so3.quat_from_matrix(so3.rotation_about([1, 0, 0], math.radians(15.0)))
        )
        todo = list(args.objectives)
        call: dict = {}

        def next_call() -> None:
            """Set the planner's objective, then call plan_attitude (from the loop below)."""
            obj = todo.pop(0)
            f = param_cli.call_async(
                SetParameters.Request(
                    parameters=[Parameter('objective', value=obj).to_parameter_msg()]
                )
            )
            call.update(obj=obj, param=f, plan=None)

        period = 1.0 / args.rate
        freqs = 0.2 + 0.8 * np.arange(n) / n
        amp = 0.2
        lo, hi = model.lower, model.upper
        mid = np.where(np.isfinite(lo) & np.isfinite(hi), 0.5 * (lo + hi), 0.0)
        msg = JointState(name=names)
        gc.collect()
        gc.freeze()
        t_start = time.monotonic()
        k = 0
        t_stop = None
        first = int(args.warmup * args.rate)  # the measured run starts after the warm-up
        while True:
            target = t_start + k * period
            now = time.monotonic()
            if t_stop is not None and now >= t_stop:
                break
            if now - t_start > 600:
                print('planning did not end within 600 s', file=sys.stderr)
                res['rc'] = 1
                break
            if target > now:
                time.sleep(target - now)
            tt = k * period
            ph = 2 * math.pi * freqs * tt
            msg.position = (mid + amp * np.sin(ph)).tolist()
            msg.velocity = (amp * 2 * math.pi * freqs * np.cos(ph)).tolist()
            ns = time.time_ns()
            ns_to_stamp(ns, msg.header.stamp)
            pub.publish(msg)
            if k >= first:
                sent.append(ns)
            # the calls: the first at sample 500 of the measured run, each next one when the
            # previous has returned (its objective set first over the parameter service)
            if k == first + 500 and todo:
                next_call()
            if call.get('param') is not None and call['param'].done():
                call['param'] = None
                call['t0'] = time.time_ns()
                call['plan'] = plan_cli.call_async(req)
            if call.get('plan') is not None and call['plan'].done():
                r = call['plan'].result()
                windows.append(
                    {
                        'name': f'{call["obj"]} plan',
                        't0': call['t0'],
                        't1': time.time_ns(),
                        'plan_s': r.planning_time,
                        'ok': r.success,
                    }
                )
                print(f'  {call["obj"]}: {r.message} ({r.planning_time:.3f} s)', flush=True)
                call.clear()
                if todo:
                    next_call()
                else:
                    t_stop = time.monotonic() + 1.0
            k += 1
        t_q, seen = time.monotonic(), -1
        while time.monotonic() - t_q < 0.5:
            if len(got['gauge']) != seen:
                seen, t_q = len(got['gauge']), time.monotonic()
            time.sleep(0.05)
        for w in [{'name': 'whole run', 't0': sent[0], 't1': sent[-1]}] + windows:
            stamps = [x for x in sent if w['t0'] <= x <= w['t1']]
            row = {**w, 'sent': len(stamps)}
            for who in ('gauge', 'relay'):
                d = got[who]
                lat = [(d[x] - x) * 1e-6 for x in stamps if x in d]
                row[who] = _lat_stats(lat)
                row[f'{who}_dropped'] = len(stamps) - len(lat)
            res['windows'].append(row)
            g, b = row['gauge'], row['relay']
            print(
                f'  {w["name"]:15s} {len(stamps):6d} samples: gauge p50 {g["p50"]:.3f} p99 '
                f'{g["p99"]:.3f} max {g["max"]:.3f} ms, {row["gauge_dropped"]} dropped; relay '
                f'p50 {b["p50"]:.3f} p99 {b["p99"]:.3f} max {b["max"]:.3f} ms, '
                f'{row["relay_dropped"]} dropped',
                flush=True,
            )
        if not all(w['ok'] for w in windows):
            res['rc'] = 1
    finally:
        gc.unfreeze()
        ex.shutdown()
        spin.join(2.0)
        node.destroy_node()
        rclpy.try_shutdown()
        for proc, what in ((launcher, 'launcher'), (relay, 'relay')):
            if not _stop_child(proc, what, log, 30):
                res['rc'] = 1
    return res


def _spin_quiet(ex) -> None:
    try:
        ex.spin()
    except Exception:
        pass


if __name__ == '__main__':
    sys.exit(main())
