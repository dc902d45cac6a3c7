"""rosbag2 ``metadata.yaml`` (version 9, as ``ros2 bag record -s mcap`` writes it on kilted, jazzy).

Layout (top key ``rosbag2_bagfile_information``): ``version``, ``storage_identifier``,
``duration.nanoseconds``, ``starting_time.nanoseconds_since_epoch``, ``message_count``,
``topics_with_message_count[] {topic_metadata {name, type, serialization_format,
offered_qos_profiles, type_description_hash}, message_count}``, ``compression_format``,
``compression_mode``, ``relative_file_paths``, ``files[] {path, starting_time, duration,
message_count}``, ``custom_data``, ``ros_distro`` (the distribution this process runs on,
:func:`gauge_ros.rosdistro.name`, as rosbag2 writes its ``ROS_DISTRO``).  Versions 4..9 are read.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from gauge_ros import rosdistro
from gauge_ros.errors import BagError
from gauge_ros.io import qos as qosmod

METADATA_FILE = 'metadata.yaml'
VERSION = 9


@dataclass
class TopicInfo:
    """One recorded topic (one rosbag2 ``topic_metadata`` + its count)."""

    name: str
    type: str
    serialization_format: str = 'cdr'
    offered_qos_profiles: list = field(default_factory=list)  # version-9 profile dicts
    type_description_hash: str = ''
    message_count: int = 0
    message_definition: str = ''  # schema text (from the MCAP schema; not in metadata.yaml)


@dataclass
class FileInfo:
    """One storage file of the bag, as ``metadata.yaml`` lists it."""

    path: str
    starting_time_ns: int = 0
    duration_ns: int = 0
    message_count: int = 0


@dataclass
class BagMetadata:
    """The ``rosbag2_bagfile_information`` of ``metadata.yaml`` (version 9)."""

    version: int = VERSION
    storage_identifier: str = 'mcap'
    starting_time_ns: int = 0
    duration_ns: int = 0
    message_count: int = 0
    topics: list = field(default_factory=list)  # [TopicInfo]
    files: list = field(default_factory=list)  # [FileInfo]
    relative_file_paths: list = field(default_factory=list)
    compression_format: str = ''
    compression_mode: str = ''
    custom_data: dict = field(default_factory=dict)
    ros_distro: str = field(default_factory=rosdistro.name)

    def to_dict(self) -> dict:
        """The YAML document as rosbag2 writes it (version 9 field names)."""
        return {
            'rosbag2_bagfile_information': {
                'version': int(self.version),
                'storage_identifier': self.storage_identifier,
                'duration': {'nanoseconds': int(self.duration_ns)},
                'starting_time': {'nanoseconds_since_epoch': int(self.starting_time_ns)},
                'message_count': int(self.message_count),
                'topics_with_message_count': [
                    {
                        'topic_metadata': {
                            'name': t.name,
                            'type': t.type,
                            'serialization_format': t.serialization_format,
                            'offered_qos_profiles': [
                                qosmod.normalize(p) for p in t.offered_qos_profiles
                            ],
                            'type_description_hash': t.type_description_hash,
                        },
                        'message_count': int(t.message_count),
                    }
                    for t in self.topics
                ],
                'compression_format': self.compression_format,
                'compression_mode': self.compression_mode,
                'relative_file_paths': list(self.relative_file_paths),
                'files': [
                    {
                        'path': f.path,
                        'starting_time': {'nanoseconds_since_epoch': int(f.starting_time_ns)},
                        'duration': {'nanoseconds': int(f.duration_ns)},
                        'message_count': int(f.message_count),
                    }
                    for f in self.files
                ],
                'custom_data': {str(k): str(v) for k, v in self.custom_data.items()} or None,
                'ros_distro': self.ros_distro,
            }
        }

    def to_yaml(self) -> str:
        """The ``metadata.yaml`` text."""
        return yaml.safe_dump(self.to_dict(), sort_keys=False, default_flow_style=False)


def write_metadata(bag_dir: str | Path, metadata: BagMetadata) -> Path:
    """Write ``bag_dir/metadata.yaml`` atomically (temp file + rename)."""
    path = Path(bag_dir) / METADATA_FILE
    tmp = path.with_suffix('.yaml.tmp')
    with open(tmp, 'w', encoding='utf-8') as fh:
        fh.write(metadata.to_yaml())
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)
    return path


def _ns(node: dict[str, Any] | None, key: str, sub: str) -> int:
    v = (node or {}).get(key) or {}
    return int(v.get(sub, 0)) if isinstance(v, dict) else 0


def parse_metadata(text: str, where: str = METADATA_FILE) -> BagMetadata:
    """metadata.yaml text -> BagMetadata (BagError, one line, on anything malformed)."""
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise BagError(f'{where}: not YAML ({str(exc).splitlines()[0]})') from None
    if not isinstance(doc, dict) or not isinstance(doc.get('rosbag2_bagfile_information'), dict):
        raise BagError(f'{where}: no rosbag2_bagfile_information section')
    info = doc['rosbag2_bagfile_information']
    try:
        version = int(info.get('version', 0))
        topics = []
        for item in info.get('topics_with_message_count') or []:
            tm = item['topic_metadata']
            topics.append(
                TopicInfo(
                    name=str(tm['name']),
                    type=str(tm['type']),
                    serialization_format=str(tm.get('serialization_format', 'cdr')),
                    offered_qos_profiles=qosmod.parse(tm.get('offered_qos_profiles')),
                    type_description_hash=str(tm.get('type_description_hash') or ''),
                    message_count=int(item.get('message_count', 0)),
                )
            )
        files = [
            FileInfo(
                path=str(f['path']),
                starting_time_ns=_ns(f, 'starting_time', 'nanoseconds_since_epoch'),
                duration_ns=_ns(f, 'duration', 'nanoseconds'),
                message_count=int(f.get('message_count', 0)),
            )
            for f in info.get('files') or []
        ]
        rel = [str(p) for p in info.get('relative_file_paths') or [f.path for f in files]]
        return BagMetadata(
            version=version,
            storage_identifier=str(info.get('storage_identifier', '')),
            starting_time_ns=_ns(info, 'starting_time', 'nanoseconds_since_epoch'),
            duration_ns=_ns(info, 'duration', 'nanoseconds'),
            message_count=int(info.get('message_count', 0)),
            topics=topics,
            files=files,
            relative_file_paths=rel,
            compression_format=str(info.get('compression_format') or ''),
            compression_mode=str(info.get('compression_mode') or ''),
            custom_data=dict(info.get('custom_data') or {}),
            ros_distro=str(info.get('ros_distro') or ''),
        )
    except BagError:
        raise
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise BagError(f'{where}: malformed ({type(exc).__name__}: {exc})') from None


def read_metadata(bag_dir: str | Path) -> BagMetadata:
    """``bag_dir/metadata.yaml`` -> BagMetadata (BagError, one line, when unreadable)."""
    path = Path(bag_dir) / METADATA_FILE
    try:
        text = path.read_text(encoding='utf-8')
    except (OSError, UnicodeDecodeError) as exc:
        raise BagError(f'cannot read {path}: {exc}') from None
    return parse_metadata(text, str(path))
