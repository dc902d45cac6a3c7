"""The process supervisor of ``gauge-ros launch --processes``: death reported, restart, signals.

Children here are tiny Python programs (no ROS), so each test takes about a second; the
ROS node processes under the supervisor are covered in test_nodes_integration.py.
"""

import os
import signal
import subprocess
import sys
import textwrap
import threading
import time

import pytest

from gauge_ros.nodes.supervisor import ChildSpec, Supervisor

# A child that records the signal it got into a file, then exits 0 (like a node on Ctrl-C).
SIGNAL_CHILD = textwrap.dedent('''
    import signal, sys, time, pathlib
    out = pathlib.Path(sys.argv[1])
    def handler(signum, frame):
        out.write_text(signal.Signals(signum).name)
        sys.exit(0)
    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)
    print('ready', flush=True)
    while True:
        time.sleep(0.05)
''')

# A child that counts its starts in a file and dies with code 3 the first two times.
CRASH_CHILD = textwrap.dedent('''
    import sys, time, pathlib
    p = pathlib.Path(sys.argv[1])
    n = int(p.read_text()) + 1 if p.exists() else 1
    p.write_text(str(n))
    if n <= 2:
        sys.exit(3)
    while True:
        time.sleep(0.05)
''')


def _wait(pred, timeout=10.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(0.02)
    return False


def _run_in_thread(sup):
    box = {}
    th = threading.Thread(
        target=lambda: box.setdefault('rc', sup.run(install_signal_handlers=False))
    )
    th.start()
    return th, box


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM])
def test_stop_signal_forwarded_to_every_child(tmp_path, sig):
    files = [tmp_path / f'c{i}.txt' for i in range(2)]
    sup = Supervisor(
        [
            ChildSpec(f'c{i}', [sys.executable, '-c', SIGNAL_CHILD, str(f)])
            for i, f in enumerate(files)
        ],
        log=lambda s: None,
    )
    th, box = _run_in_thread(sup)
    assert _wait(lambda: all(sup.pid(f'c{i}') for i in range(2)))
    time.sleep(1.0)  # let the children install their handlers
    sup.request_stop(sig)
    th.join(20)
    assert not th.is_alive()
    assert box['rc'] == 0
    assert [f.read_text() for f in files] == [sig.name, sig.name]
    assert any('forwarding' in e for e in sup.events)


def test_dead_child_reported_and_not_restarted_by_default(tmp_path):
    count = tmp_path / 'n.txt'
    sup = Supervisor(
        [ChildSpec('crashy', [sys.executable, '-c', CRASH_CHILD, str(count)])], log=lambda s: None
    )
    rc = sup.run(install_signal_handlers=False)
    assert rc == 1
    assert count.read_text() == '1'
    assert 'child crashy exited with code 3' in sup.events


def test_respawn_restarts_a_dying_child(tmp_path):
    count = tmp_path / 'n.txt'
    sup = Supervisor(
        [ChildSpec('crashy', [sys.executable, '-c', CRASH_CHILD, str(count)])],
        respawn=True,
        respawn_delay=0.1,
        log=lambda s: None,
    )
    th, box = _run_in_thread(sup)
    assert _wait(lambda: count.exists() and count.read_text() == '3')
    assert _wait(lambda: sup.pid('crashy') is not None)
    sup.request_stop(signal.SIGTERM)
    th.join(20)
    assert sum('exited with code 3' in e for e in sup.events) == 2
    assert sum(e.startswith('restarting crashy') for e in sup.events) == 2


def test_killed_child_is_reported_with_its_signal(tmp_path):
    f = tmp_path / 'c.txt'
    sup = Supervisor(
        [
            ChildSpec('victim', [sys.executable, '-c', SIGNAL_CHILD, str(f)]),
            ChildSpec('other', [sys.executable, '-c', SIGNAL_CHILD, str(tmp_path / 'o.txt')]),
        ],
        log=lambda s: None,
    )
    th, box = _run_in_thread(sup)
    assert _wait(lambda: sup.pid('victim') and sup.pid('other'))
    os.kill(sup.pid('victim'), signal.SIGKILL)
    assert _wait(lambda: 'child victim killed by signal SIGKILL' in sup.events)
    assert sup.pid('other') is not None  # the others keep running
    time.sleep(0.5)
    sup.request_stop(signal.SIGINT)
    th.join(20)
    assert box['rc'] == 1


def test_supervisor_process_forwards_terminal_sigint(tmp_path):
    """The supervisor as a program: SIGINT to it reaches the child, which exits cleanly."""
    f = tmp_path / 'c.txt'
    prog = textwrap.dedent(f'''
        import sys
        from gauge_ros.nodes.supervisor import ChildSpec, Supervisor
        child = {SIGNAL_CHILD!r}
        sup = Supervisor([ChildSpec('c', [sys.executable, '-c', child, {str(f)!r}])])
        sys.exit(sup.run())
    ''')
    proc = subprocess.Popen(
        [sys.executable, '-c', prog], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    assert proc.stdout.readline().strip() == '[c] ready'
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=20)
    assert proc.returncode == 0, err
    assert f.read_text() == 'SIGINT'
    assert 'forwarding SIGINT to c' in err
