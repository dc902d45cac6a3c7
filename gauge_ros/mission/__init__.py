"""The demo mission (``gauge-ros demo``) and its pictures."""

from gauge_ros.mission.mission import TARGETS, MissionError, MissionResult, run_mission

__all__ = ['TARGETS', 'MissionError', 'MissionResult', 'run_mission']
