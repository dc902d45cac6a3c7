"""Test-only helpers, imported as ``helpers.*`` (pytest puts test/ on sys.path, test/ has no
__init__.py); one concept per module: closed-form cases (``cases``), robots and cached models
(``robots``), MuJoCo runs and bags (``sim_bags``, ``imu_bags``, ``spinning_cat``,
``sim_truth``), synthetic joint bags (``joint_bags``), attitude errors (``attitude_errors``),
``gauge-ros play`` driving (``play``), ROS probes (``ros``) and trajectories
(``trajectories``).  Test modules import from here, never from each other."""
