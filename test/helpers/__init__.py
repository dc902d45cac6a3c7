"""Test-only helpers (closed-form cases, ROS probes, trajectories); imported as ``helpers.*``
(pytest puts test/ on sys.path, test/ has no __init__.py)."""
