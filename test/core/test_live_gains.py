"""Live gain changes in the core: ``live_change`` validates as a params file, ``Controller.retune`` keeps the run.

References: the params-file loader's own errors for the same values; a controller started with the
new gains (after the change the two must compute the same commands from the same memory); the
reference trajectory formula of MODEL.md section 6 for a re-timed T_r.
"""

from __future__ import annotations

import pytest

from halfcar_ros.core.controllers import make_controller
from halfcar_ros.core.params import LIVE_PARAMETERS, ParamError, defaults, live_change, params_from_mapping
from halfcar_ros.core.simulation import simulate
from halfcar_ros.topics import CONTROLLER_STATE, STATE

CS = CONTROLLER_STATE.index


def test_the_live_set_is_the_gains_and_the_reference_time() -> None:
    gains = {f"controller.{n}" for n in ("k_1", "k_2", "k_3", "k_4", "gamma_1", "gamma_2", "kappa_1", "kappa_2")}
    assert set(LIVE_PARAMETERS) == gains | {"controller.forgetting", "controller.T_r", "controller.c_sky"}


@pytest.mark.parametrize(
    ("name", "value"),
    [("controller.k_1", -1.0), ("controller.k_1", 12), ("controller.T_r", 0.0), ("controller.gamma_1", "big")],
)
def test_live_change_rejects_what_the_params_file_rejects(name: str, value: object) -> None:
    with pytest.raises(ParamError) as from_file:
        params_from_mapping({name: value}, "file.yaml")
    with pytest.raises(ParamError) as live:
        _live({name: value})
    assert live.value.message == from_file.value.message and live.value.param == name


def _live(changes: dict[str, object]) -> object:
    return live_change(defaults(), changes, "ros2 param set")


def test_live_change_refuses_a_parameter_fixed_for_the_run_and_names_the_live_ones() -> None:
    with pytest.raises(ParamError, match=r"fixed for the run.*controller\.k_1") as raised:
        _live({"vehicle.M": 1200.0})
    assert raised.value.param == "vehicle.M"
    with pytest.raises(ParamError, match=r"unknown parameter; did you mean 'controller\.k_1'"):
        _live({"controller.k1": 12.0})


def test_live_change_returns_new_params_and_keeps_the_source() -> None:
    base = defaults()
    new = live_change(base, {"controller.k_1": 12.0, "controller.T_r": 1.0}, "ros2 param set")
    assert new.controller.k_1 == 12.0 and new.controller.T_r == 1.0 and new.source == base.source
    assert base.controller.k_1 == 10.0  # unchanged


@pytest.mark.parametrize("algorithm", ["conventional", "composite", "skyhook"])
def test_after_a_retune_the_controller_computes_what_one_started_with_the_new_gains_would(algorithm: str) -> None:
    """Retune at step 300; from there on, the same commands as a controller that had the new gains
    all along and was given the retuned one's memory (estimates, regression data, reference)."""
    old = defaults().with_values(**{"controller.algorithm": algorithm, "sim.duration": 0.6})
    changes = {"controller.k_1": 14.0, "controller.gamma_1": 2e-5, "controller.kappa_2": 300.0,
               "controller.forgetting": 0.3, "controller.c_sky": 2500.0}  # fmt: skip
    new = old.with_values(**changes)
    states = simulate(old).topics[STATE.name]
    retuned = make_controller(old)
    for row in states[:300]:
        retuned.step_values(row.tolist())
    fresh = make_controller(new)
    for attr in ("theta_1_hat", "theta_2_hat", "P_1", "Q_1", "P_2", "Q_2", "_pf_1", "_yf_1", "_pf_2", "_yf_2",
                 "_ref", "_prev"):  # fmt: skip
        setattr(fresh, attr, getattr(retuned, attr))
    retuned.retune(new)
    for row in states[300:]:
        assert retuned.step_values(row.tolist()) == fresh.step_values(row.tolist())


def test_a_new_reference_time_re_times_the_reference_from_the_same_start() -> None:
    params = defaults().with_values(**{"controller.algorithm": "composite"})
    ctl = make_controller(params)
    z_0, zd_0, phi_0, phid_0 = 0.02, 0.1, 0.01, -0.05
    start = [0.0] * STATE.size
    for name, value in (("z_c", z_0), ("z_c_dot", zd_0), ("phi", phi_0), ("phi_dot", phid_0)):
        start[STATE.index(name)] = value
    ctl.step_values(start)
    ctl.retune(params.with_values(**{"controller.T_r": 0.8}))
    later = list(start)
    later[STATE.index("t")] = 0.3
    later[STATE.index("k")] = 300.0
    cs = ctl.step_values(later)[2]
    assert cs[CS("z_c_ref")] == pytest.approx(_quartic(0.3, z_0, zd_0, 0.8), rel=1e-12)
    assert cs[CS("phi_ref")] == pytest.approx(_quartic(0.3, phi_0, phid_0, 0.8), rel=1e-12)


def _quartic(t: float, q_0: float, v_0: float, T_r: float) -> float:
    """MODEL.md section 6, eq. 90: q_d(t) = (1 - s)^3 (q_0 + (3 q_0 + v_0 T_r) s), s = t / T_r."""
    s = t / T_r
    return (1.0 - s) ** 3 * (q_0 + (3.0 * q_0 + v_0 * T_r) * s)


def test_retune_refuses_anything_but_the_live_parameters() -> None:
    params = defaults()
    ctl = make_controller(params)
    with pytest.raises(ValueError, match=r"controller\.M_hat_0"):
        ctl.retune(params.with_values(**{"controller.M_hat_0": 1200.0}))
    assert ctl.params is params
