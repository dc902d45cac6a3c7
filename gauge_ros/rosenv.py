"""ROS 2 process environment: keep DDS on this machine, give runs their own domain and logs.

Kilted ignores ``ROS_LOCALHOST_ONLY``; without ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` Fast
DDS multicasts discovery on the LAN.  Every launcher, demo, benchmark and test goes through
:func:`ensure_local_discovery` (user-facing tools: keep a range the user chose) or
:func:`isolated_env` (tests, demo, benchmarks: a fresh domain id and log folder).
"""

from __future__ import annotations

import contextlib
import os
import sys
import tempfile

DISCOVERY_VAR = 'ROS_AUTOMATIC_DISCOVERY_RANGE'


def ensure_local_discovery(environ=None, announce=None) -> str:
    """Set ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` unless the user chose a range.

    Returns a one-line description of the discovery range in force; ``announce`` (e.g. print)
    receives it.  Also sets ``AMENT_PREFIX_PATH`` to this interpreter's prefix when unset, as
    the pip-installed ROS wheels need for ament_index lookups.
    """
    env = os.environ if environ is None else environ
    env.setdefault('AMENT_PREFIX_PATH', sys.prefix)
    if env.get(DISCOVERY_VAR):
        line = f'{DISCOVERY_VAR}={env[DISCOVERY_VAR]} (set by you)'
    else:
        env[DISCOVERY_VAR] = 'LOCALHOST'
        line = (
            f'{DISCOVERY_VAR}=LOCALHOST '
            '(DDS stays on this machine; set it to SUBNET to reach the LAN)'
        )
    if announce is not None:
        announce(f'gauge_ros: {line}, ROS_DOMAIN_ID={env.get("ROS_DOMAIN_ID", "0")}')
    return line


@contextlib.contextmanager
def isolated_env(environ=None, prefix='gauge_ros_'):
    """Context: LOCALHOST discovery, a unique free ``ROS_DOMAIN_ID``, a temporary ``ROS_LOG_DIR``.

    Modifies ``environ`` (default ``os.environ``) in place and restores it on exit, so child
    processes started inside inherit the isolation.
    """
    from domain_coordinator import domain_id  # noqa: PLC0415 - optional: ROS test tooling

    env = os.environ if environ is None else environ
    saved = {
        k: env.get(k) for k in (DISCOVERY_VAR, 'ROS_DOMAIN_ID', 'ROS_LOG_DIR', 'AMENT_PREFIX_PATH')
    }
    with domain_id() as did, tempfile.TemporaryDirectory(prefix=prefix + 'log_') as logdir:
        env[DISCOVERY_VAR] = 'LOCALHOST'
        env['ROS_DOMAIN_ID'] = str(did)
        env['ROS_LOG_DIR'] = logdir
        env.setdefault('AMENT_PREFIX_PATH', sys.prefix)
        try:
            yield env
        finally:
            for k, v in saved.items():
                if v is None:
                    env.pop(k, None)
                else:
                    env[k] = v
