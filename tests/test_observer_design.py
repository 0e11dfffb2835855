"""controllers.observer.design: the robots' observer gains in closed form place the requested
poles exactly, for any leader matrix and nonzero nominal frequency; what cannot be placed is
refused by name."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from scipy.signal import place_poles

from controllers.errors import BadShape, BadValue
from controllers.model.system import LinearSystem
from controllers.observer.design import (
    RK4_REAL_STABILITY,
    design_observer,
    nominal_exosystem,
    realised_poles,
    rk4_pole_limit,
    robot_observer_gains,
)
from models.paper_form import paper_matrices
from scenarios.robots import parse as parse_robots

DEFAULT = [-4.0, -5.0, -6.0, -7.0, -8.0, -9.0]
POLE_SETS = [DEFAULT, [-9.0, -4.0, -7.0, -5.0, -8.0, -6.0], [-0.1, -0.5, -2.0, -10.0, -30.0, -90.0],
             [-3.0, -3.001, -3.002, -3.003, -3.004, -3.005], [-1.0, -2.0, -3.0, -4.0, -5.0, -6.0]]
LEADERS = [-0.2 * np.eye(2), 0.20944 * np.array([[0.0, -1.0], [1.0, 0.0]]),
           np.array([[-0.3, 0.1], [0.05, -0.7]])]
FREQUENCIES = [0.5, 2.0, -0.5, 1e-3, 10.0]


def _error_dynamics(system: LinearSystem, D0: np.ndarray, G1, G2) -> np.ndarray:
    """(6, 6) ``[[A, E1], [0, D0]] - [G1; G2] [C, E2]``."""
    Aaug = np.block([[system.A, system.E1], [np.zeros((4, 2)), D0]])
    Caug = np.hstack([system.C, system.E2])
    return Aaug - np.vstack([G1, G2]) @ Caug


@pytest.mark.parametrize("A", LEADERS, ids=["converge", "circle", "general"])
@pytest.mark.parametrize("w", FREQUENCIES)
@pytest.mark.parametrize("poles", POLE_SETS, ids=[str(k) for k in range(len(POLE_SETS))])
def test_the_closed_form_places_exactly_the_requested_poles(A, w, poles):
    system, D0 = paper_matrices(A), nominal_exosystem(w)
    gains = design_observer(system, D0, poles, 3, 0.3)
    G1, G2 = gains.G1[0], gains.G2[0]
    assert np.all(gains.G1 == G1) and np.all(gains.G2 == G2)  # one design for every agent
    got = np.sort(np.linalg.eigvals(_error_dynamics(system, D0, G1, G2)).real)
    np.testing.assert_allclose(got, np.sort(poles), rtol=1e-9, atol=0)
    np.testing.assert_allclose(realised_poles(G1, G2, w), np.sort(poles), rtol=1e-9, atol=0)
    np.testing.assert_array_equal(gains.P[0], 0.3 * system.E2.T)


def test_the_poles_are_dealt_to_the_axes_as_place_poles_dealt_the_defaults():
    G1, G2 = robot_observer_gains(-0.2 * np.eye(2), 0.5, DEFAULT)
    # x axis: px = -6, the pair (-4, -8); y axis: px = -7, the pair (-5, -9)
    np.testing.assert_array_equal(G1, [[6.0, 0.0, 1.0, 0.0], [0.0, 7.0, 0.0, 1.0]])
    assert G2[0, 2] == 12.0 and G2[2, 2] == 32.0 / 0.5 - 0.5  # l2 = -(pa + pb), l3
    assert G2[1, 3] == 14.0 and G2[3, 3] == 45.0 / 0.5 - 0.5
    np.testing.assert_array_equal(G2[:, :2], -0.2 * -np.array([[12.0, 0], [0, 14.0], [63.5, 0],
                                                                 [0, 89.5]]))


def test_repeated_poles_are_placed_as_jordan_blocks():
    system, D0 = paper_matrices(-0.2 * np.eye(2)), nominal_exosystem(0.5)
    for poles in ([-4.0, -4.0, -6.0, -7.0, -8.0, -9.0], [-4.0] * 4 + [-8.0, -9.0], [-5.0] * 6):
        gains = design_observer(system, D0, poles, 1, 0.0)  # place_poles refused 5 and 6 alike
        np.testing.assert_allclose(realised_poles(gains.G1[0], gains.G2[0], 0.5), sorted(poles),
                                   rtol=1e-7)
        # the eigenvalues of a Jordan block are found to about the square root of the rounding
        M = _error_dynamics(system, D0, gains.G1[0], gains.G2[0])
        np.testing.assert_allclose(np.sort(np.linalg.eigvals(M).real), sorted(poles), rtol=1e-6)


def test_place_poles_places_the_same_poles_with_other_gains():
    """The design this replaced: scipy's place_poles, where it succeeds, gives error dynamics
    with the same eigenvalues, but its gain matrix is one of many (and depends on the BLAS
    kernel); the closed form is one fixed solution."""
    for A in LEADERS:
        system = paper_matrices(A)
        for w in (0.5, 2.0):
            D0 = nominal_exosystem(w)
            Aaug = np.block([[system.A, system.E1], [np.zeros((4, 2)), D0]])
            Caug = np.hstack([system.C, system.E2])
            for poles in POLE_SETS[:3]:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", UserWarning)
                    L = place_poles(Aaug.T, Caug.T, poles).gain_matrix.T
                ref = np.sort(np.linalg.eigvals(Aaug - L @ Caug).real)
                gains = design_observer(system, D0, poles, 1, 0.0)
                M = _error_dynamics(system, D0, gains.G1[0], gains.G2[0])
                np.testing.assert_allclose(np.sort(np.linalg.eigvals(M).real), ref, rtol=1e-8)


def test_what_cannot_be_placed_is_refused_by_name():
    system = paper_matrices(-0.2 * np.eye(2))
    with pytest.raises(BadValue, match=r"\[observer\] nominal_frequency = 0 cannot be placed: "
                                        "a constant-bias exosystem"):
        design_observer(system, nominal_exosystem(0.0), DEFAULT, 4, 0.3)
    with pytest.raises(BadShape, match=r"\[observer\] poles needs 6 values, got 5"):
        design_observer(system, nominal_exosystem(0.5), DEFAULT[:5], 4, 0.3)
    with pytest.raises(BadValue, match="must be finite and negative"):
        design_observer(system, nominal_exosystem(0.5), [-4.0, -5.0, 0.0, -7.0, -8.0, -9.0], 4, 0)
    with pytest.raises(BadValue, match="must be a list of 6 numbers"):
        design_observer(system, nominal_exosystem(0.5), ["a"] * 6, 4, 0.3)
    # a frequency so high against the poles that w + l3 = pa pb / w is lost to rounding
    with pytest.raises(BadValue, match=r"cannot be placed with these sensors at this nominal "
                                        r"frequency \(placed at"):
        design_observer(system, nominal_exosystem(1e9), DEFAULT, 4, 0.3)
    # gains that overflow
    with pytest.raises(BadValue, match=r"placed at overflow"):
        design_observer(system, nominal_exosystem(1e-300), [-1e200] * 6, 4, 0.3)
    other = LinearSystem.from_values(system.A, np.ones((4, 2)), system.E1, system.E2)
    with pytest.raises(BadValue, match="needs the robots' paper form"):
        design_observer(other, nominal_exosystem(0.5), DEFAULT, 4, 0.3)
    with pytest.raises(BadValue, match="needs the robots' paper form"):
        design_observer(system, np.eye(4), DEFAULT, 4, 0.3)


def test_the_reader_refuses_poles_faster_than_the_observer_step_can_follow():
    z = -RK4_REAL_STABILITY  # RK4's amplification 1 + z + z^2/2 + z^3/6 + z^4/24 is 1 there
    assert abs(1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24 - 1.0) < 1e-14
    assert rk4_pole_limit(0.01) == pytest.approx(-278.53, abs=0.01)
    base = {"name": "t", "plant": "robots", "run": {"ctrl_dt": 0.02, "seconds": 1.0}}
    parse_robots({**base, "observer": {"poles": [-4.0, -5.0, -6.0, -7.0, -8.0, -270.0]}})
    with pytest.raises(BadValue, match=r"\[observer\] poles: the fastest, -300.0, is beyond "
                                        r"what the observer's RK4 step of 0.01 s"):
        parse_robots({**base, "observer": {"poles": [-4.0, -5.0, -6.0, -7.0, -8.0, -300.0]}})
    parse_robots({**base, "observer": {"poles": [-4.0, -5.0, -6.0, -7.0, -8.0, -300.0],
                                        "substeps": 4}})
    with pytest.raises(BadValue, match=r"nominal_frequency = 0 cannot be placed"):
        parse_robots({**base, "observer": {"nominal_frequency": 0.0}})


def test_error_matrix_is_the_observer_error_of_a_simulated_step():
    """error_matrix is what the observer's error obeys: one Euler step of the plant and of the
    observer (zero input, exosystem at D0) moves [x~; d~] by h F [x~; d~] exactly."""
    from controllers.observer.design import error_matrix
    from models.paper_form import imu_matrices

    rng = np.random.default_rng(3)
    system = imu_matrices(-0.2 * np.eye(2), 0.5)
    D0 = nominal_exosystem(0.5)
    G1, G2 = rng.normal(size=(2, 6)), rng.normal(size=(4, 6))
    x, d, xh, dh = rng.normal(size=2), rng.normal(size=4), rng.normal(size=2), rng.normal(size=4)
    h = 1e-3
    y = system.C @ x + system.E2 @ d
    yt = y - system.C @ xh - system.E2 @ dh
    x1, d1 = x + h * (system.A @ x + system.E1 @ d), d + h * (D0 @ d)
    xh1 = xh + h * (system.A @ xh + system.E1 @ dh + G1 @ yt)
    dh1 = dh + h * (D0 @ dh + G2 @ yt)
    e0, e1 = np.concatenate([x - xh, d - dh]), np.concatenate([x1 - xh1, d1 - dh1])
    F = error_matrix(system, D0, G1, G2)
    np.testing.assert_allclose(e1, e0 + h * F @ e0, rtol=0, atol=1e-12)


def test_rk4_growth_is_the_amplification_of_a_scalar_rk4_step():
    from controllers.observer.design import rk4_growth
    from controllers.sim.integrate import rk4_step

    for lam, h in ((-3.0, 0.01), (-300.0, 0.01), (-1.0 + 5.0j, 0.2)):
        F = np.array([[lam.real, -lam.imag], [lam.imag, lam.real]]) if isinstance(lam, complex) \
            else np.array([[lam]])
        got, worst = rk4_growth(F, h)
        y1 = rk4_step(lambda t, y, F=F: F @ y, 0.0, np.eye(F.shape[0])[0], h)
        assert got == pytest.approx(np.linalg.norm(y1), rel=1e-12)
        assert abs(worst.real - np.real(lam)) < 1e-9


@pytest.mark.parametrize("scale, words", [
    (0.0, "does not decay"),  # no correction: the exosystem's modes stay on the axis
    # stable, but far beyond RK4's interval
    (300.0, r"RK4 step of 0.01 s \(ctrl_dt / substeps\) cannot follow"),
])
def test_given_gains_the_observer_cannot_run_are_refused_before_the_run(scale, words):
    from scenarios import load

    data = load("certified")
    for k in ("G1", "G2"):
        data["observer"][k] = (scale * np.array(data["observer"][k])).tolist()
    with pytest.raises(BadValue, match=words):
        parse_robots(data)


def test_the_committed_certified_gains_pass_the_rk4_check_with_room():
    from controllers.observer.design import error_matrix, rk4_growth
    from scenarios.robots import load_robot_scenario

    sc = load_robot_scenario("certified")
    h = sc.ctrl_dt / sc.observer_substeps
    for i in range(sc.observer.G1.shape[0]):
        F = error_matrix(sc.system, nominal_exosystem(0.5), sc.observer.G1[i], sc.observer.G2[i])
        assert np.max(np.linalg.eigvals(F).real) < -1.0
        assert rk4_growth(F, h)[0] < 0.99
