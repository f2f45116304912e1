"""Test benches of the fusion (pure: numpy/scipy, no rclpy): what an unseen user's drive has.

* :mod:`.drive` - a simulated urban car drive as a user's bag would hold it (issue 15): engine
  vibration, a consumer MEMS IMU of the TDK ICM-456xx class, 1 Hz RTK fixes, stops, turns, a
  reverse manoeuvre; written as a rosbag2 MCAP bag with only ``/imu/data`` and ``/gps/fix``,
  the truth beside it.
* :mod:`.simulate` - trajectories with their ideal and corrupted IMU, GNSS fixes (ECEF, J2
  gravity, Earth rate); :mod:`.simulate_raw` - raw pseudorange/Doppler epochs of such a drive
  from the simulator's GNSS receiver (moved out of the estimator core, issue 19).
* :mod:`.score` - the issue's acceptance metrics of ``/gps/filtered`` against a reference track.
* :mod:`.matrix` - the acceptance matrix (``python -m mwcv_localization.testing.matrix``).
* :mod:`.walk` - the rtklibexplorer walk scored on its withheld RTK epochs
  (``python -m mwcv_localization.testing.walk``).

Kept out of the estimator core on purpose: this package generates and scores test scenarios;
the core never imports it.
"""
