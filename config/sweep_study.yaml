# The default study of `make sweep` (doc/claims.md, "Where the claims hold"): 18 road x conventional-gain
# cells crossed with 112 Sobol points over the vehicle's truth, the controller's initial estimates, the
# payload step, speed and the gains of both laws: 2016 scenarios, each run passive, conventional and
# composite (5 s at 1 kHz). The estimate bounds are widened so that every truth, loaded or not, lies
# inside them (otherwise no estimate could reach it).
base: halfcar.yaml
controllers: [passive, conventional, composite]
fixed:
  sim.duration: 5.0
  controller.M_min: 800.0
  controller.M_max: 2000.0
  controller.I_min: 300.0
  controller.I_max: 1100.0
chunk: 8
axes:
  road:
    - {road.type: iso8608, road.iso_class: A, label: ISO A}
    - {road.type: iso8608, road.iso_class: B, label: ISO B}
    - {road.type: iso8608, road.iso_class: C, label: ISO C}
    - {road.type: iso8608, road.iso_class: D, label: ISO D}
    - {road.type: iso8608, road.iso_class: E, label: ISO E}
    - {road.type: bump, label: bump}
  conventional gamma:   # adaptation gain of the conventional law (1e-2: high enough to adapt)
    - {controller.gamma_1@conventional: 1.0e-5, controller.gamma_2@conventional: 1.0e-5, label: 1e-5}
    - {controller.gamma_1@conventional: 1.0e-3, controller.gamma_2@conventional: 1.0e-3, label: 1e-3}
    - {controller.gamma_1@conventional: 1.0e-2, controller.gamma_2@conventional: 1.0e-2, label: 1e-2}
sample:
  method: sobol
  count: 112
  seed: 16
  ranges:
    vehicle.M: [900.0, 1500.0]
    vehicle.I: [400.0, 800.0]
    controller.M_hat_0: [900.0, 1500.0]
    controller.I_hat_0: [400.0, 800.0]
    vehicle.payload_dM: [0.0, 400.0]
    vehicle.payload_dI: [0.0, 150.0]
    vehicle.payload_t: [1.0, 4.0]
    road.speed: [10.0, 30.0]
    road.iso_seed: [1, 1000]
    controller.k_1: [3.0, 30.0]
    controller.k_2: [3.0, 30.0]
    controller.k_3: [3.0, 30.0]
    controller.k_4: [3.0, 30.0]
    controller.kappa_1@composite: [50.0, 2000.0]
    controller.kappa_2@composite: [50.0, 2000.0]
    controller.forgetting@composite: [0.0, 1.0]
