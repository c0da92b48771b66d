# Scenario "iso_c": an ISO 8608 class C (average) random road at 20 m/s (72 km/h), seeded and
# reproducible; the rear wheel follows the front wheel's track (a+b)/V later. The body starts at rest.
# Parameters not given here take their defaults (config/halfcar.yaml, doc/parameters.md).
/**:
  ros__parameters:
    initial:
      z_c: 0.0
      phi: 0.0
    road:
      type: iso8608
      iso_class: C
      iso_seed: 1
      speed: 20.0
