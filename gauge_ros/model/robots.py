"""Where robot descriptions come from: a file, a bundled robot, or example-robot-data.

``resolve_robot(spec)`` accepts
  * an existing path to a URDF file,
  * the name of a bundled robot (``config/robots/<name>.urdf``, see :func:`list_bundled`),
  * the name of a robot of the ``example-robot-data`` PyPI package (installed as a cmeel
    package: its URDFs live under ``<site-packages>/cmeel.prefix/share/example-robot-data/
    robots/``), by file stem (``solo12``, ``borinot_flying_arm_2``, ``g1_29dof_rev_1_0``) or by
    one of the short aliases in :data:`ERD_ALIASES` (``g1``, ``solo``...).
"""

from __future__ import annotations

import site
import sys
import sysconfig
from pathlib import Path

from gauge_ros.errors import ModelError
from gauge_ros.paths import config_dir

#: short names for example-robot-data robots whose file stem is long
ERD_ALIASES = {
    'g1': 'g1_29dof_rev_1_0',
    'g1_29dof': 'g1_29dof_rev_1_0',
    'g1_with_hand': 'g1_29dof_with_hand_rev_1_0',
    'borinot': 'borinot_flying_arm_2',
    'hextilt': 'hextilt_flying_arm_5',
    'talos': 'talos_reduced',
    'ur5': 'ur5_robot',
    'ur10': 'ur10_robot',
    'ur3': 'ur3_robot',
}

#: the Franka Panda's "ready" pose (the named state of franka_ros / MoveIt's panda config,
#: rad): the arm folded up, clear of its limits; the usual start for planning on a Panda
PANDA_READY = {
    'panda_joint1': 0.0,
    'panda_joint2': -0.785,
    'panda_joint3': 0.0,
    'panda_joint4': -2.356,
    'panda_joint5': 0.0,
    'panda_joint6': 1.571,
    'panda_joint7': 0.785,
}


def bundled_dir() -> Path:
    """The directory that holds the bundled URDFs: ``robots/`` of :func:`gauge_ros.paths.config_dir`
    (source tree, ament install, ament index, then the interpreter's share/gauge_ros)."""
    return config_dir() / 'robots'


def list_bundled() -> list[str]:
    """Names of the bundled robots (``config/robots/*.urdf`` without the extension)."""
    d = bundled_dir()
    return sorted(p.stem for p in d.glob('*.urdf')) if d.is_dir() else []


def example_robot_data_dir() -> Path | None:
    """``.../cmeel.prefix/share/example-robot-data/robots`` of the running interpreter, or None."""
    roots = []
    try:
        import cmeel  # noqa: PLC0415 - optional: where example-robot-data is installed

        roots.append(Path(cmeel.__file__).resolve().parents[1])
    except Exception:  # pragma: no cover - cmeel missing
        pass
    roots.append(Path(sysconfig.get_paths()['purelib']))
    try:
        roots += [Path(p) for p in site.getsitepackages()]
    except Exception:  # pragma: no cover
        pass
    roots += [Path(p) for p in sys.path if p]
    for r in roots:
        d = r / 'cmeel.prefix' / 'share' / 'example-robot-data' / 'robots'
        if d.is_dir():
            return d
    return None


def _erd_index(d: Path) -> dict[str, Path]:
    index: dict[str, Path] = {}
    for p in sorted(d.rglob('*.urdf')):
        index.setdefault(p.stem, p)  # first in sorted order wins for duplicate stems
    return index


def list_example_robot_data() -> list[str]:
    """URDF stems available from example-robot-data (empty when it is not installed)."""
    d = example_robot_data_dir()
    return sorted(_erd_index(d)) if d else []


def resolve_robot(spec: object) -> Path:
    """Turn a path, a bundled name or an example-robot-data name into an existing URDF path.

    Raises :class:`gauge_ros.errors.ModelError` (one line) when nothing matches.
    """
    if spec is None or str(spec).strip() == '':
        raise ModelError(
            'no robot given: pass a URDF path or a robot name '
            f'(bundled: {", ".join(list_bundled())})'
        )
    s = str(spec).strip()
    p = Path(s).expanduser()
    if p.is_file():
        return p.resolve()
    if p.suffix.lower() in ('.urdf', '.xml') or '/' in s:
        raise ModelError(f'URDF file not found: {s}')
    name = s
    bundled = bundled_dir() / f'{name}.urdf'
    if bundled.is_file():
        return bundled
    d = example_robot_data_dir()
    if d is not None:
        index = _erd_index(d)
        stem = ERD_ALIASES.get(name, name)
        if stem in index:
            return index[stem]
    hint = f'bundled robots: {", ".join(list_bundled())}'
    if d is None:
        hint += '; example-robot-data is not installed (pip install example-robot-data)'
    else:
        hint += '; or an example-robot-data URDF name such as solo12, g1, borinot_flying_arm_2'
    raise ModelError(f'unknown robot {name!r} (not a file; {hint})')
