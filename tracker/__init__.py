"""mudeca.tracker: frames, the radar measurement model, sensors and plots (and the EKF tracker)."""
