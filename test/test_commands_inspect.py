"""gauge-ros inspect: numbers, best pairs, the curvature map PNG and one-line errors."""

import re
import subprocess
import sys

import matplotlib.image as mpimg
import numpy as np
import pytest

from gauge_ros.cli import main
from gauge_ros.commands import inspect as insp
from gauge_ros.model import FreeFloatingModel


def run_cli(capsys, *argv):
    rc = main(['inspect', *argv])
    out = capsys.readouterr()
    return rc, out.out, out.err


def test_inspect_prints_model_numbers(capsys):
    rc, out, err = run_cli(
        capsys, '--urdf', 'satellite_arm', '--positions', 'arm_joint2=0.8', 'arm_joint4=-1.1'
    )
    assert rc == 0, err
    m = FreeFloatingModel.from_robot('satellite_arm')
    q, _ = m.joint_state_to_q(['arm_joint2', 'arm_joint4'], [0.8, -1.1])
    gt = m.gauge_terms(q, np.zeros(m.n))
    mass = float(re.search(r'total mass: (\S+) kg', out).group(1))
    assert mass == pytest.approx(89.8, rel=1e-6)
    com = [
        float(x) for x in re.search(r'CoM in the reference frame \[m\]: (.*)', out).group(1).split()
    ]
    assert np.allclose(com, gt.com, atol=1e-5)
    ev = np.linalg.eigvalsh(gt.locked_inertia)
    cond = float(re.search(r'condition number: (\S+)', out).group(1))
    assert cond == pytest.approx(ev[-1] / ev[0], rel=1e-3)
    # the connection table: rows x y z, columns = joints
    assert 'arm_joint1' in out and 'arm_joint7' in out
    rows = {
        ax: [float(v) for v in re.search(rf'^\s+{ax}\s+(.*)$', out, re.M).group(1).split()]
        for ax in 'xyz'
    }
    assert np.allclose([rows['x'], rows['y'], rows['z']], gt.connection, atol=5e-4, rtol=1e-3)


def test_best_pairs_agree_with_finite_differences(capsys):
    """inspect's best pair per axis (analytic F) is the brute-force argmax of the FD curvature."""
    rc, out, _ = run_cli(
        capsys,
        '--urdf',
        'satellite_arm',
        '--positions',
        'arm_joint2=0.8',
        'arm_joint4=-1.1',
        '--top',
        '1',
    )
    assert rc == 0
    m = FreeFloatingModel.from_robot('satellite_arm')
    q, _ = m.joint_state_to_q(['arm_joint2', 'arm_joint4'], [0.8, -1.1])
    n = m.n
    F = np.zeros((n, n, 3))
    for a in range(n):
        for b in range(a + 1, n):
            F[a, b] = m.curvature(q, a, b, method='fd')
    for axis, ax in enumerate('xyz'):
        a, b = np.unravel_index(np.argmax(np.abs(F[:, :, axis])), (n, n))
        line = re.search(rf'about {ax}: \((\w+), (\w+)\) F=(\S+)', out)
        assert (line.group(1), line.group(2)) == (m.joint_names[a], m.joint_names[b])
        assert float(line.group(3)) == pytest.approx(F[a, b, axis], rel=1e-3)


def test_falling_cat_turns_about_its_spine(capsys):
    """Kane-Scher: looping the two bend joints turns the cat about its spine (x)."""
    rc, out, _ = run_cli(capsys, '--urdf', 'falling_cat')
    assert rc == 0
    fx = float(re.search(r'about x: \(spine_pitch, spine_yaw\) F=(\S+)', out).group(1))
    assert fx > 1.0
    assert re.search(r'about y: \(spine_pitch, spine_yaw\) F=\+0\b', out)


def test_plot_writes_a_curvature_map(tmp_path, capsys):
    out_png = tmp_path / 'ccf.png'
    rc, out, err = run_cli(
        capsys,
        '--urdf',
        'drone_arm',
        '--positions',
        'arm_pitch=0.4',
        '--plot',
        str(out_png),
        '--grid',
        '15',
    )
    assert rc == 0, err
    assert 'written to' in out
    data = out_png.read_bytes()
    assert data[:8] == b'\x89PNG\r\n\x1a\n' and len(data) > 10_000

    img = mpimg.imread(out_png)
    assert img.shape[0] > 300 and img.shape[1] > 300 and img.std() > 0.05
    # the mapped values are the model's curvature at the grid points
    m = FreeFloatingModel.from_robot('drone_arm')
    q = np.array([0.0, 0.4])
    ga, gb, Z = insp.curvature_map(m, q, 0, 1, 0, grid=5)
    qq = np.array([ga[3], gb[1]])
    assert Z[1, 3] == pytest.approx(m.curvature(qq, 0, 1, method='fd')[0], abs=1e-9)


@pytest.mark.parametrize(
    'argv,match',
    [
        (['--urdf', 'no_such_robot'], 'unknown robot'),
        (['--urdf', '/tmp/none/x.urdf'], 'not found'),
        (['--urdf', 'falling_cat', '--positions', 'tail=1'], "unknown joint name.*'tail'"),
        (['--urdf', 'falling_cat', '--positions', 'spine_yaw'], 'NAME=VALUE'),
        (['--urdf', 'falling_cat', '--positions', 'spine_yaw=abc'], 'not a number'),
        (['--urdf', 'falling_cat', '--positions', 'spine_yaw=nan'], 'finite'),
        (['--urdf', 'falling_cat', '--reference-frame', 'tail'], "reference frame 'tail'"),
        (['--urdf', 'falling_cat', '--plot', '/no/such/dir/x.png'], 'does not exist'),
    ],
)
def test_bad_input_is_one_line(capsys, argv, match):
    rc, out, err = run_cli(capsys, *argv)
    assert rc == 1
    assert out == ''
    lines = err.strip().splitlines()
    assert len(lines) == 1 and re.search(match, lines[0]), err
    assert lines[0].startswith('gauge-ros inspect: error:')


def test_broken_urdf_file_no_traceback(tmp_path):
    bad = tmp_path / 'broken.urdf'
    bad.write_text('<robot name="x"><link name="a"></robot>')
    proc = subprocess.run(
        [sys.executable, '-m', 'gauge_ros.cli', 'inspect', '--urdf', str(bad)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 1
    assert 'Traceback' not in proc.stderr
    assert proc.stderr.strip().count('\n') == 0 and 'not valid XML' in proc.stderr
