# Scenario "bump": the body starts at rest and meets one cosine bump (MODEL.md section 8),
# 5 cm high and 5 m long at 12.5 m/s (45 km/h), front wheel at t = 0.5 s, rear wheel (a+b)/V later.
# Parameters not given here take their defaults (config/halfcar.yaml, doc/parameters.md).
/**:
  ros__parameters:
    initial:
      z_c: 0.0
      phi: 0.0
    road:
      type: bump
      speed: 12.5
      bump_height: 0.05
      bump_length: 5.0
      bump_start: 0.5
