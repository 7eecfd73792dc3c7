"""The balance estimator (estimation.kalman): its equations against a plain numpy reference step
for step, convergence of the model-error state to a known lean bias and to the rest-line shift of
a centre-of-mass offset, consistency of its covariance (the error inside 3 sigma), no effect
beyond a stated tolerance with a perfect sensor and model, never a non-finite estimate, and the
same estimate in every loop (compiled, Python, the Python-level StateEstimator)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import atlas_balance as ab
from atlas_balance.controllers.base import Command, Controller
from atlas_balance.errors import InputError
from atlas_balance.estimation import ROBOT, EstimatorError, KalmanSettings, StateEstimator, estimator_settings
from atlas_balance.estimation import kalman as KF

P = ab.AcrobotParams.seed_example()
DT = 1e-3


# ------------------------------------------------------------------ a plain reference


def reference_filter(params, kf, z, dt):
    """The filter of kalman's docstring written plainly with numpy matrices: z rows are
    (q1m, q2m, q1dm, q2dm). Returns the estimated (q1, q1_dot, beta) of every row."""
    a, b, c, d, e = params.constants
    A_, B_ = a + b, 2 * c
    r = math.sqrt(A_ * A_ - B_ * B_)

    def phi(q2):
        return 0.5 * q2 + (b - a) / r * math.atan(math.sqrt((A_ - B_) / (A_ + B_)) * math.tan(0.5 * q2))

    def m(q2):
        return a + b + 2 * c * math.cos(q2), b + c * math.cos(q2)

    def g1(q1, q2):
        return d * math.sin(q1) + e * math.sin(q1 + q2)

    lean, rate, q2sd, q2dsd = kf[KF.KF_LEAN_SD], kf[KF.KF_RATE_SD], kf[KF.KF_Q2_SD], kf[KF.KF_Q2D_SD]

    def R(q2, w2):
        m11, m12 = m(q2)
        rr = m12 / m11
        return np.diag([lean**2 + (rr * q2sd) ** 2, rate**2 + (rr * q2dsd) ** 2])

    q1m, q2m, q1dm, q2dm = z[0]
    m11, m12 = m(q2m)
    sb2 = kf[KF.KF_OFFSET_SD] ** 2
    x = np.array([q1m + phi(q2m), m11 * q1dm + m12 * q2dm, 0.0])
    R0 = R(q2m, q2dm)
    Pm = np.array([[R0[0, 0] + sb2, 0, -sb2], [0, m11**2 * R0[1, 1], 0], [-sb2, 0, sb2]])
    q2a, w2a = q2m, q2dm
    out = [(q1m, q1dm, 0.0)]
    for q1m, q2m, q1dm, q2dm in z[1:]:
        Q, h, beta = x
        m11a, _ = m(q2a)
        m11b, m12b = m(q2m)
        fq0, fh0 = h / m11a, -g1(Q - phi(q2a), q2a)
        Qp, hp = Q + dt * fq0, h + dt * fh0
        x = np.array([Q + 0.5 * dt * (fq0 + hp / m11b), h + 0.5 * dt * (fh0 - g1(Qp - phi(q2m), q2m)), beta])
        q1a = Q - phi(q2a)
        k = -(d * math.cos(q1a) + e * math.cos(q1a + q2a))
        mm = 0.5 * (m11a + m11b)
        A = np.array([[0, 1 / mm], [k, 0]])
        F = np.eye(3)
        F[:2, :2] = np.eye(2) + A * dt + A @ A * dt * dt / 2
        s = (kf[KF.KF_ACCEL_SD] * mm) ** 2
        Qd = np.zeros((3, 3))
        Qd[:2, :2] = s * np.array([[dt**3 / (3 * mm**2), dt**2 / (2 * mm)], [dt**2 / (2 * mm), dt]])
        Qd[2, 2] = kf[KF.KF_DRIFT_SD] ** 2 * dt
        m12a = b + c * math.cos(q2a)  # the encoder's noise on the gravity torque
        Qd[1, 1] += (dt * (-k * m12a / m11a - e * math.cos(q1a + q2a)) * q2sd) ** 2
        Pm = F @ Pm @ F.T + Qd
        H = np.array([[1, 0, 1], [0, 1 / m11b, 0]])
        y = np.array([q1m + phi(q2m), q1dm + m12b * q2dm / m11b]) - H @ x
        S = H @ Pm @ H.T + R(q2m, q2dm)
        K = Pm @ H.T @ np.linalg.inv(S)
        still = abs(q2m) <= kf[KF.KF_LEARN_Q2] and abs(q2dm) <= kf[KF.KF_LEARN_Q2D]
        if not still:
            K[2] = 0.0  # the consider state (Schmidt): beta held
        x = x + K @ y
        IKH = np.eye(3) - K @ H
        Pm = IKH @ Pm @ IKH.T + K @ R(q2m, q2dm) @ K.T  # Joseph's form: right for any gain
        q2a, w2a = q2m, q2dm
        out.append((x[0] - phi(q2m), (x[1] - m12b * q2dm) / m11b, x[2]))
    return np.array(out)


def noisy_measurements(run, lean_sd, rate_sd, bias=0.0, seed=0):
    rng = np.random.default_rng(seed)
    n = len(run.t)
    return np.column_stack([run.q[:, 0] + bias + lean_sd * rng.standard_normal(n),
                            run.q[:, 1] + lean_sd * rng.standard_normal(n),
                            run.qd[:, 0] + rate_sd * rng.standard_normal(n),
                            run.qd[:, 1] + rate_sd * rng.standard_normal(n)])


def run_filter(settings, z, lean_sd, rate_sd, params=P):
    f = StateEstimator(params, settings, lean_sd, rate_sd, 0.0, 0.0)
    rows = [f.reset(z[0, :2], z[0, 2:], DT)]
    rows += [f.update(zz[:2], zz[2:]) for zz in z[1:]]
    return f, rows


@pytest.fixture(scope="module")
def recorded_run():
    c = ab.make_controller("sliding-pd", P)
    return ab.simulate(P, c, x0=(0.05, 0, 0, 0), duration=3.0)


@pytest.mark.parametrize("kw", [{}, {"learn_q2": 10.0, "accel_sd": 0.05}, {"learn_q2": 0.0}])
def test_the_filter_equals_a_plain_numpy_reference_step_for_step(recorded_run, kw):
    s = KalmanSettings(**kw)
    z = noisy_measurements(recorded_run, 1e-3, 1e-2, bias=2e-3)
    f = StateEstimator(P, s, 1e-3, 1e-2)  # the encoder as noisy as the IMU here
    rows = [f.reset(z[0, :2], z[0, 2:], DT)] + [f.update(zz[:2], zz[2:]) for zz in z[1:]]
    ref = reference_filter(P, s.vector(1e-3, 1e-2), z, DT)
    got = np.array([(r.q[0], r.qd[0], r.offset) for r in rows])
    assert np.max(np.abs(got - ref)) < 1e-9


# ------------------------------------------------------------------ what it estimates


def test_a_known_lean_bias_is_learned_at_rest():
    """The robot at rest at the balanced pose, the IMU reading 3 mrad too much with 1 mrad noise
    (the whole robot's filter, ROBOT): the offset converges to the bias (within 0.3 mrad after
    5 s) and the lean to the truth (within half the noise's std)."""
    n = 5000
    z = np.zeros((n, 4))
    rng = np.random.default_rng(1)
    z[:, 0] = 3e-3 + 1e-3 * rng.standard_normal(n)
    z[:, 2] = 1e-2 * rng.standard_normal(n)
    f, rows = run_filter(ROBOT, z, 1e-3, 1e-2)
    assert rows[-1].offset == pytest.approx(3e-3, abs=3e-4)
    assert abs(rows[-1].q[0]) < 5e-4
    assert rows[-1].sd[2] < rows[0].sd[2] / 5  # it knows that it knows


def test_a_centre_of_mass_offset_is_learned_as_the_rest_line_shift():
    """The true robot balances leaning q1* (its centre of mass off the model's, so its rest line
    is shifted), read without bias: the filter, whose model rests at 0, explains the still robot
    by an offset beta = q1* (the observable combination: estimation.observability)."""
    n = 5000
    q1s = -2.5e-3
    z = np.zeros((n, 4))
    z[:, 0] = q1s
    _, rows = run_filter(ROBOT, z, 0.0, 0.0)
    assert rows[-1].offset == pytest.approx(q1s, abs=1e-4)
    assert abs(rows[-1].q[0]) < 1e-4


def test_the_error_stays_inside_its_3_sigma_band_on_a_long_noisy_run():
    """20 s at 1 mrad / 10 mrad/s of noise with the controller behind the filter: the lean's error
    is within 3 of the filter's own standard deviations at >= 99 % of the instants, and its rate's."""
    c = ab.make_controller("sliding-pd", P)
    run = ab.simulate(P, c, x0=(0.02, 0, 0, 0), duration=20.0, estimator="kf", angle_noise=1e-3, rate_noise=1e-2,
                      seed=4)
    e = run.estimate
    err = np.abs(e["q1_hat"] - run.q[:, 0])
    err_d = np.abs(e["q1_dot_hat"] - run.qd[:, 0])
    assert np.mean(err <= 3 * e["q1_sd"]) >= 0.99
    assert np.mean(err_d <= 3 * e["q1_dot_sd"]) >= 0.99
    assert np.sqrt(np.mean(err**2)) < 1e-3  # and it filters: less than the sensor's own 1 mrad


def test_with_a_perfect_sensor_and_model_the_estimator_changes_no_result():
    """Tolerance: 1e-4 rad on the trajectory, the same status and settle time within 2 ms."""
    c = ab.make_controller("sliding-pd", P)
    raw = ab.simulate(P, c, x0=(0.05, 0, 0, 0), duration=6.0)
    est = ab.simulate(P, c, x0=(0.05, 0, 0, 0), duration=6.0, estimator="kf")
    assert est.status == raw.status == "balanced"
    assert np.max(np.abs(est.q - raw.q)) < 1e-4
    assert est.settle_time == pytest.approx(raw.settle_time, abs=2e-3)


# ------------------------------------------------------------------ finite, always

finite_or_not = st.one_of(st.floats(-1.0, 1.0), st.sampled_from([math.nan, math.inf, -math.inf]))


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(finite_or_not, finite_or_not, finite_or_not, finite_or_not), min_size=1, max_size=40))
def test_the_estimate_is_never_non_finite(meas):
    """Random measurements, NaN and inf among them: every estimate is finite, a bad one is held
    and counted."""
    f = StateEstimator(P, "kf", 1e-3, 1e-2)
    bad = 0
    for k, (a, b, c, d) in enumerate(meas):
        est = f.reset((a, b), (c, d), DT) if k == 0 else f.update((a, b), (c, d))
        bad += not all(math.isfinite(v) for v in (a, b, c, d))
        assert all(math.isfinite(v) for v in (*est.q, *est.qd, est.offset, *est.sd))
        assert est.held >= bad


def test_a_non_finite_measurement_is_held_and_said():
    f = StateEstimator(P, "kf", 1e-3, 1e-2)
    f.reset((0.01, 0.0), (0.0, 0.0), DT)
    good = f.update((0.01, 0.0), (0.0, 0.0))
    held = f.update((math.nan, 0.0), (0.0, 0.0))
    assert held.held == 1 and good.held == 0
    assert abs(held.q[0] - good.q[0]) < 1e-4  # one period's prediction from the last estimate


# ------------------------------------------------------------------ every loop, one filter


def test_the_compiled_and_the_python_loop_run_the_same_filter():
    class Wrapped(Controller):
        """A user's object around the compiled law: runs in the Python loop."""

        def __init__(self):
            self.inner = ab.make_controller("sliding-pd", P)
            self.params = P
            self.model_vector = self.inner.model_vector

        def reset(self, t0, q, qd, dt):
            self.inner.reset(t0, q, qd, dt)

        def __call__(self, t, q, qd):
            return self.inner(t, q, qd)

    kw = dict(x0=(0.03, 0, 0, 0), duration=1.0, estimator="kf", angle_noise=1e-3, rate_noise=1e-2, seed=7)
    a = ab.simulate(P, ab.make_controller("sliding-pd", P), **kw)
    b = ab.simulate(P, Wrapped(), **kw)
    assert np.array_equal(a.q, b.q)
    assert np.array_equal(a.estimate["q1_hat"], b.estimate["q1_hat"])


def test_a_user_controller_reads_the_estimate_through_the_same_interface():
    """A controller object gets the estimate as its (q, qd) and, if it asks (observe_estimate),
    the whole Estimate: the lean it is called with is the recorded q1_hat."""

    class Probe(Controller):
        params = P

        def __init__(self):
            self.seen, self.estimates = [], []

        def observe_estimate(self, est):
            self.estimates.append(est)

        def __call__(self, t, q, qd):
            self.seen.append(q[0])
            return Command(0.0, 0.0, 0.0, 0.0, 0.0)

    c = Probe()
    run = ab.simulate(P, c, x0=(0.01, 0, 0, 0), duration=0.2, estimator="kf", angle_noise=2e-3, seed=3)
    n = len(c.seen)
    assert n == len(run.t)
    np.testing.assert_array_equal(np.array(c.seen), run.estimate["q1_hat"][:n])
    assert c.estimates[-1].q[0] == c.seen[-1]
    assert np.std(np.array(c.seen) - run.q[:n, 0]) < 2e-3  # filtered: less than the 2 mrad of noise


def test_a_user_controller_without_params_cannot_run_behind_the_estimator():
    class Bare(Controller):
        def __call__(self, t, q, qd):
            return Command(0.0, 0.0, 0.0, 0.0, 0.0)

    with pytest.raises(InputError, match="params"):
        ab.simulate(P, Bare(), x0=(0.01, 0, 0, 0), duration=0.1, estimator="kf")


def test_batch_runs_use_the_estimator_like_single_runs():
    c = ab.make_controller("sliding-pd", P)
    x0 = np.array([[0.02, 0, 0, 0], [-0.03, 0, 0.1, 0]])
    kw = dict(estimator="kf", angle_noise=1e-3, rate_noise=1e-2, seed=5)
    batch = ab.simulate_batch(P, c, x0, 2.0, **kw)
    for i in range(2):
        one = ab.simulate(P, c, x0=x0[i], duration=2.0, options=ab.SimulationOptions(**{**kw, "seed": 5 + i}))
        np.testing.assert_array_equal(batch.final_state[i], one.final_state)


# ------------------------------------------------------------------ settings


@pytest.mark.parametrize("bad", ["kalman", 3, KalmanSettings, None.__class__])
def test_a_bad_estimator_is_refused_naming_it(bad):
    with pytest.raises(EstimatorError, match="estimator="):
        estimator_settings(bad)
    with pytest.raises(InputError, match="estimator"):
        ab.SimulationOptions(estimator=bad)


@pytest.mark.parametrize("field", ["accel_sd", "offset_sd", "lean_sd", "learn_q2"])
@pytest.mark.parametrize("value", [-1.0, math.nan, math.inf])
def test_a_bad_noise_setting_is_refused_naming_it(field, value):
    with pytest.raises(EstimatorError, match=field):
        KalmanSettings(**{field: value})


def test_the_extended_filter_follows_a_stroke_the_linearised_one_loses(recorded_run):
    """The note's recovery (q2 up to 1.27 rad) read with 1 mrad / 10 mrad/s of noise by the
    whole robot's filter (ROBOT: its model trusted): the extended filter's lean error while the
    waist is beyond 0.1 rad is less than half the sensor's; the linearised one (the model at
    upright) is more than 10 times worse there."""
    import dataclasses

    z = noisy_measurements(recorded_run, 1e-3, 1e-2, seed=1)
    stroke = np.abs(recorded_run.q[:, 1]) > 0.1

    def rms(settings):
        _, rows = run_filter(settings, z, 1e-3, 1e-2)
        err = np.array([r.q[0] for r in rows]) - recorded_run.q[:, 0]
        return float(np.sqrt(np.mean(err[stroke] ** 2)))

    ext, lin = rms(ROBOT), rms(dataclasses.replace(ROBOT, linearised=True))
    assert ext < 0.5e-3
    assert lin > 10 * ext


def test_a_saved_run_has_the_estimate_columns(tmp_path):
    from atlas_balance.simulation.io import load_run, save_result

    c = ab.make_controller("sliding-pd", P)
    run = ab.simulate(P, c, x0=(0.02, 0, 0, 0), duration=0.3, estimator="kf", angle_noise=1e-3, seed=2)
    for name in ("run.csv", "run.npz"):
        save_result(run, tmp_path / name)
        cols = load_run(tmp_path / name).columns
        np.testing.assert_allclose(cols["q1_hat"], run.estimate["q1_hat"], rtol=1e-9, atol=1e-15)  # CSV: 10 digits
        np.testing.assert_allclose(cols["offset_sd"], run.estimate["offset_sd"], rtol=1e-9, atol=1e-15)
        np.testing.assert_allclose(cols["P_betabeta"], run.estimate["offset_sd"] ** 2, rtol=1e-8, atol=1e-18)
        np.testing.assert_allclose(cols["P_hh"], run.estimate["P_hh"], rtol=1e-9, atol=1e-18)


def test_the_command_line_takes_the_estimator_and_reports_it(tmp_path):
    """simulate --lean-noise gives auto = kf (said in the JSON, the estimate at the end); --estimator
    none overrides it; a bad value is one line and exit 2."""
    import json
    import subprocess
    import sys

    def run(*extra):
        return subprocess.run([sys.executable, "-m", "atlas_balance", "simulate", "--q1", "0.02", "--duration", "0.5",
                               "--json", *extra], capture_output=True, text=True, timeout=300)

    r = run("--lean-noise", "0.001", "--seed", "1")
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert d["estimator"] == "kf" and d["final_estimate"]["q1_sd"] > 0
    d = json.loads(run("--lean-noise", "0.001", "--estimator", "none").stdout)
    assert d["estimator"] == "none" and d["final_estimate"] is None
    d = json.loads(run().stdout)
    assert d["estimator"] == "none"  # a perfect sensor: auto is none
    bad = run("--estimator", "ekf")
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1 and "ekf" in bad.stderr


def test_the_filter_predicts_across_the_delay():
    """A perfect but 10 ms late sensor: behind the filter (told the delay) limit-aware recovers
    from a lean it loses reading the late measurement raw, and the estimate handed to it is the
    current state, not the late one (closer to it than the late reading, rms over the run)."""
    c = ab.make_controller("limit-aware", P, limits=dict(q2_max=0.6, tau_max=2000.0, q2d_max=100.0))
    kw = dict(x0=(0.02, 0, 0, 0), duration=4.0, delay=0.01, q2_limit=0.6, tau_max=2000.0, q2d_limit=100.0)
    raw = ab.simulate(P, c, **kw)
    est = ab.simulate(P, c, estimator="kf", **kw)
    assert not raw.settled and est.settled
    err = est.estimate["q1_hat"] - est.q[:, 0]
    late = est.q[:-10, 0] - est.q[10:, 0]  # what a 10 ms late reading is off by
    assert np.sqrt(np.mean(err**2)) < 0.2 * np.sqrt(np.mean(late**2))


def test_the_python_loop_predicts_across_the_delay_as_the_compiled_one():
    class Wrapped(Controller):
        def __init__(self):
            self.inner = ab.make_controller("sliding-pd", P)
            self.params, self.model_vector = P, self.inner.model_vector

        def reset(self, t0, q, qd, dt):
            self.inner.reset(t0, q, qd, dt)

        def __call__(self, t, q, qd):
            return self.inner(t, q, qd)

    kw = dict(x0=(0.03, 0, 0, 0), duration=1.0, estimator="kf", delay=0.005, angle_noise=1e-3, seed=2)
    a = ab.simulate(P, ab.make_controller("sliding-pd", P), **kw)
    b = ab.simulate(P, Wrapped(), **kw)
    assert np.array_equal(a.q, b.q)
