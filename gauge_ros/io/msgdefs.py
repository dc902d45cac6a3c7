"""Message definitions for MCAP schemas: the rosbag2 ``ros2msg`` full text and the RIHS01 hash.

rosbag2 (``rosbag2_cpp::LocalMessageDefinitionSource``) stores, per message type, the
top-level ``.msg`` text followed, for every dependency (depth first, each once, in sorted
order per file), by a line of 80 ``=``, a line ``MSG: <pkg>/<Type>`` (the name as it is spelled
in the referencing field) and that type's ``.msg`` text.  The ``.msg`` files are found under
``<prefix>/share/<pkg>/msg/`` for every prefix in ``AMENT_PREFIX_PATH`` plus ``sys.prefix``
(the pip-installed ROS wheels put them there).  The type hash (``RIHS01_...``) comes from the
``.json`` type description generated next to the ``.msg``.
"""

from __future__ import annotations

import functools
import json
import os
import re
import sys
from pathlib import Path

from gauge_ros.errors import BagError

DELIMITER = '=' * 80 + '\n'
PRIMITIVE_TYPES = frozenset(
    {
        'bool',
        'byte',
        'char',
        'float32',
        'float64',
        'int8',
        'uint8',
        'int16',
        'uint16',
        'int32',
        'uint32',
        'int64',
        'uint64',
        'string',
        'wstring',
    }
)
# same pattern as rosbag2: field types at line starts, optional array suffix
_FIELD_TYPE = re.compile(r'(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+')
_TYPE_NAME = re.compile(r'^([a-zA-Z0-9_]+)/(?:(msg|srv|action)/)?([a-zA-Z0-9_]+)$')


def prefixes() -> list[Path]:
    """Install prefixes searched for ``share/<pkg>/msg``: AMENT_PREFIX_PATH, then sys.prefix."""
    out = []
    for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        if p and Path(p) not in out:
            out.append(Path(p))
    if Path(sys.prefix) not in out:
        out.append(Path(sys.prefix))
    return out


def split_type(msgtype: str) -> tuple[str, str]:
    """``'pkg/msg/Type'`` or ``'pkg/Type'`` -> ``('pkg', 'Type')``; BagError otherwise."""
    m = _TYPE_NAME.match(msgtype or '')
    if not m:
        raise BagError(f'invalid message type name {msgtype!r} (expected pkg/msg/Type)')
    return m.group(1), m.group(3)


def normalize_type(msgtype: str) -> str:
    """``'pkg/Type'`` -> ``'pkg/msg/Type'``."""
    pkg, name = split_type(msgtype)
    return f'{pkg}/msg/{name}'


@functools.cache
def _find(pkg: str, name: str, ext: str) -> Path:
    for prefix in prefixes():
        path = prefix / 'share' / pkg / 'msg' / f'{name}{ext}'
        if path.is_file():
            return path
    raise BagError(
        f'no definition {pkg}/msg/{name}{ext} under share/ of '
        f'{", ".join(str(p) for p in prefixes())}'
    )


@functools.cache
def msg_text(msgtype: str) -> str:
    """The ``.msg`` file text of one type."""
    pkg, name = split_type(msgtype)
    return _find(pkg, name, '.msg').read_text(encoding='utf-8')


def dependencies(text: str, package: str) -> list[str]:
    """Non-primitive field types of a ``.msg`` text, package-qualified, sorted (as rosbag2)."""
    deps = set()
    for m in _FIELD_TYPE.finditer(text):
        t = m.group(1)
        if t in PRIMITIVE_TYPES:
            continue
        deps.add(t if '/' in t else f'{package}/{t}')
    return sorted(deps)


@functools.cache
def message_definition(msgtype: str) -> str:
    """rosbag2 ``ros2msg`` schema text of ``msgtype`` with the full dependency text."""
    seen: set[str] = set()

    def recurse(t: str) -> str:
        pkg, _ = split_type(t)
        text = msg_text(t)
        out = text
        for dep in dependencies(text, pkg):
            key = normalize_type(dep)
            if key in seen:
                continue
            seen.add(key)
            out += '\n' + DELIMITER + f'MSG: {dep}\n' + recurse(dep)
        return out

    return recurse(msgtype)


@functools.cache
def type_hash(msgtype: str) -> str:
    """RIHS01 type description hash from the generated ``.json`` ('' when not available)."""
    pkg, name = split_type(msgtype)
    try:
        data = json.loads(_find(pkg, name, '.json').read_text(encoding='utf-8'))
    except (BagError, ValueError, OSError):
        return ''
    full = f'{pkg}/msg/{name}'
    for item in data.get('type_hashes', []):
        if item.get('type_name') == full:
            return str(item.get('hash_string', ''))
    return ''
