"""mudeca.tracker: the target-tracking layer -- what a radar measures, and the track filter.

Everything above it (association, bias estimation, the loop) is built on these types and
models, in computation units (metres, seconds, radians):

- ``frames``: the common ENU frame, sensor orientations, WGS-84 sites (the paper's eq. 12);
- ``measurement``: polar <-> Cartesian, the measurement Jacobians, angle wrapping (eqs. 4-11);
- ``sensors``: :class:`~mudeca.tracker.sensors.Sensor` and the ordered ``SensorSet``;
- ``plots``: plots as arrays and their common-frame geometry;
- ``motion``: the constant-velocity model and its process noise;
- ``ekf``: the batched extended Kalman filter of the tracks;
- ``track_rules``: track initiation, M-of-N confirmation and deletion rules;
- ``tracks``: the track table around that filter and those rules (the scan protocol the
  closed loop, :mod:`mudeca.bias.loop`, drives);
- ``beams``: rotating antennas -- whether a radar rotates, when its beam crossed an azimuth.
"""
