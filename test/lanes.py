"""``make test TEST_LANES=2``: the suite in two lanes side by side, one pytest process each.

* ``--lane ros``: the tests that start ROS nodes (test/conftest.py ``in_ros_lane``), one after
  another at the normal priority, as one process runs them.  Most run a simulator or a robot
  in real time, and two of them at once on 2 cores miss their real-time bounds.
* ``--lane cpu``: every other test (models, planning, replay, bags: CPU-bound) under Linux's
  ``SCHED_IDLE`` policy (nice 19 where that is refused), so that it runs on the CPU the ROS lane
  leaves and never takes it from it.  At nice 10 it still took enough: three real-time ROS
  tests missed their bounds (the planner's 45 deg yaw on the running sim ended 19 deg off).

Each lane is its own pytest session, with its own ROS domain and log folder (test/conftest.py).
The ROS lane prints as it runs; the CPU lane's output follows once both have ended.  The exit
status is the first failing lane's; "no tests collected" (5) only when neither lane has a test
(``-k`` may select tests of one lane).

Usage: ``python test/lanes.py [PYTEST_ARGS...]`` (the same arguments go to both lanes).
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time

#: nice value of the CPU lane where SCHED_IDLE is refused
CPU_NICE = 19

#: pytest's exit status when no test was collected
NO_TESTS = 5


def _idle() -> None:
    """In the CPU lane's child: the SCHED_IDLE policy (it runs only where no other task
    wants the CPU), else nice :data:`CPU_NICE`."""
    try:
        os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
    except (AttributeError, OSError):
        os.nice(CPU_NICE)


def main(argv: list[str]) -> int:
    """Run both lanes with ``argv`` as pytest arguments; their exit status."""
    here = os.path.dirname(os.path.abspath(__file__))
    base = [sys.executable, '-m', 'pytest', here, *argv]
    t0 = time.monotonic()
    with tempfile.TemporaryFile(mode='w+') as cpu_out:
        cpu = subprocess.Popen(
            [*base, '--lane', 'cpu'],
            stdout=cpu_out,
            stderr=subprocess.STDOUT,
            preexec_fn=_idle,
        )
        try:
            print('--- lane ros (tests that start ROS nodes; the cpu lane runs beside it)')
            sys.stdout.flush()
            ros_rc = subprocess.call([*base, '--lane', 'ros'])
            cpu_rc = cpu.wait()
        except KeyboardInterrupt:
            cpu.terminate()
            cpu.wait()
            raise
        cpu_out.seek(0)
        print('--- lane cpu (the other tests, on the idle CPU)')
        sys.stdout.write(cpu_out.read())
    print(f'--- both lanes in {time.monotonic() - t0:.0f} s: ros exit {ros_rc}, cpu exit {cpu_rc}')
    # 5: no test collected; fine in one lane (``-k`` may pick tests of the other only)
    rcs = [rc for rc in (ros_rc, cpu_rc) if rc not in (0, NO_TESTS)]
    if rcs:
        return rcs[0]
    return NO_TESTS if ros_rc == cpu_rc == NO_TESTS else 0


if __name__ == '__main__':
    sys.exit(main(sys.argv[1:]))
