"""The demo's core path (issue 7): `gauge-ros demo` end to end on the bundled falling cat.

Runs the real mission in a child process (its own ROS domain, LOCALHOST discovery, temp log
dir: gauge_ros.rosenv.isolated_env), then checks the printed numbers and the artefacts."""

import re
import subprocess
import sys
from pathlib import Path

import pytest
from rosbags.highlevel import AnyReader

pytestmark = [pytest.mark.ros, pytest.mark.slow]


def test_demo_falling_cat_lands_on_its_feet(tmp_path):
    exe = str(Path(sys.executable).with_name('gauge-ros'))
    proc = subprocess.run(
        [exe, 'demo', '--robot', 'falling_cat', '--out-dir', str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out[-4000:]
    assert 'Traceback' not in out, out[-4000:]
    num = r'([0-9.]+(?:e[-+][0-9]+)?)'
    m = re.search(
        rf'error achieved-target {num} deg, predicted-target {num} deg, '
        rf'predicted-achieved {num} deg',
        out,
    )
    assert m, out[-4000:]
    achieved, predicted, pred_vs_true = map(float, m.groups())
    assert achieved <= 0.5
    assert pred_vs_true <= 0.05  # the gauge node follows the simulator
    m = re.search(rf'offline vs live prediction {num} deg', out)
    assert m and float(m.group(1)) <= 0.05, out[-4000:]
    assert re.search(
        r'achieved\s+8\d\.\d+ deg|achieved\s+9\d\.\d+ deg', out
    )  # it really turned ~90 deg
    out_dir = tmp_path / 'falling_cat'
    for name in ('attitude.png', 'omega.png', 'loop.png', 'silhouettes.png'):
        p = out_dir / name
        assert p.is_file() and p.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n', name
    assert (out_dir / 'bag' / 'metadata.yaml').is_file()
    # the bag is a real rosbag2 MCAP bag: a third-party reader opens it
    with AnyReader([out_dir / 'bag']) as reader:
        topics = {c.topic for c in reader.connections}
    assert {'/joint_states', '/gauge/attitude', '/sim/ground_truth'} <= topics
