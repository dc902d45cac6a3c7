"""A third-party Foxglove WebSocket client for the tests: ``foxglove_client.cjs`` on node with
the pinned npm packages (@foxglove/ws-protocol, @foxglove/rosmsg,
@foxglove/rosmsg2-serialization, ws), installed once into a cache folder
(``GAUGE_ROS_NPM_CACHE``, default ``~/.cache/gauge_ros/npm``); and the layout's topics."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
from pathlib import Path

import pytest

from helpers.ros import ChildProcess

__all__ = ['NPM_PACKAGES', 'client_command', 'layout_paths', 'resolve_path', 'summary']

#: the client's npm packages, pinned
NPM_PACKAGES = {
    '@foxglove/ws-protocol': '0.8.0',
    '@foxglove/rosmsg': '5.0.5',
    '@foxglove/rosmsg2-serialization': '3.1.0',
    'ws': '8.23.0',
}
SCRIPT = Path(__file__).with_name('foxglove_client.cjs')


def _installed(modules: Path) -> bool:
    for name, version in NPM_PACKAGES.items():
        meta = modules / name / 'package.json'
        if not meta.is_file() or json.loads(meta.read_text()).get('version') != version:
            return False
    return True


def client_command(url: str, seconds: float) -> list[str]:
    """The command of the client for ``url``, listening ``seconds``; installs the npm
    packages into the cache first when they are missing; skips the test without node/npm.

    Args:
        url: the server's ``ws://HOST:PORT``.
        seconds: how long the client listens before it prints its summary.

    Returns:
        The command (node, the script, the cache's node_modules, url, seconds).
    """
    node, npm = shutil.which('node'), shutil.which('npm')
    if node is None or npm is None:
        pytest.skip('node/npm not installed: no third-party Foxglove client to test with')
    cache = Path(os.environ.get('GAUGE_ROS_NPM_CACHE', Path.home() / '.cache/gauge_ros/npm'))
    modules = cache / 'node_modules'
    if not _installed(modules):
        cache.mkdir(parents=True, exist_ok=True)
        if not (cache / 'package.json').is_file():
            (cache / 'package.json').write_text('{"private": true}\n')
        specs = [f'{n}@{v}' for n, v in NPM_PACKAGES.items()]
        r = subprocess.run(
            [npm, 'install', '--no-audit', '--no-fund', *specs],
            cwd=cache,
            capture_output=True,
            text=True,
            timeout=300,
            check=False,
        )
        assert r.returncode == 0 and _installed(modules), r.stdout + r.stderr
    return [node, str(SCRIPT), str(modules), url, str(seconds)]


def summary(client: ChildProcess) -> dict:
    """The client's summary line (after it exited)."""
    for line in client.lines:
        if line.startswith('{') and '"event":"summary"' in line:
            return json.loads(line)
    raise AssertionError(f'the Foxglove client printed no summary:\n{client.output()}')


def _walk(node: object, out: list[str]) -> None:
    if isinstance(node, dict):
        for key, value in node.items():
            if key in ('topic', 'topicToRender', 'value') and isinstance(value, str):
                out.append(value)
            elif key == 'topics' and isinstance(value, dict):
                out.extend(value)
            else:
                _walk(value, out)
    elif isinstance(node, list):
        for item in node:
            _walk(item, out)


def layout_paths(layout: dict) -> list[str]:
    """Every topic or message path (``/topic.field[0]``) the layout's panels name."""
    out: list[str] = []
    _walk(layout['configById'], out)
    return [p for p in out if p.startswith('/')]


def topic_of(path: str) -> str:
    """The topic of a message path: ``/gauge/omega.vector.x`` -> ``/gauge/omega``."""
    return path.split('.', 1)[0]


_SEGMENT = re.compile(r'^([A-Za-z_][A-Za-z0-9_]*)((?:\[(?::|\d+)\])*)$')


def resolve_path(message: object, path: str) -> list:
    """The values of the message path's fields in a decoded ``message`` (``[:]`` slices give
    every element); AssertionError where a field does not exist."""
    values = [message]
    rest = path.split('.', 1)[1] if '.' in path else ''
    for seg in [s for s in rest.split('.') if s]:
        m = _SEGMENT.match(seg)
        assert m, f'{path}: cannot parse {seg!r}'
        values = [v[m.group(1)] for v in values]
        for index in re.findall(r'\[(:|\d+)\]', m.group(2)):
            values = (
                [x for v in values for x in v] if index == ':' else [v[int(index)] for v in values]
            )
    return values
