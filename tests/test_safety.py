"""Nothing non-finite reaches an actuator: the sliding-mode laws near the b4 = 0 singularity, the
command guard of every loop (non-finite rejected and held, every entry bounded by the model),
the servo, and truthful summaries."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from numba import njit

from atlas_balance import AcrobotParams, SimulationOptions, make_controller, simulate, simulate_batch
from atlas_balance.controllers import Command, names
from atlas_balance.controllers import kernels as CK
from atlas_balance.controllers.sliding_mode import B4_GUARD
from atlas_balance.model import kernels as MK
from atlas_balance.model.gravity import fit_gravity_model

Q2_STAR = 1.2765429192077065  # b4 = 0 for the note's example with the fitted gravity model
SINGULAR_STATES = [(-0.312072227050655, Q2_STAR, 0.0, 0.0), (0.0, Q2_STAR, 0.0, 0.0)]


def _b4(params, q2):
    g = fit_gravity_model(params).model
    m11 = params.a + params.b + 2 * params.c * math.cos(q2)
    m12 = params.b + params.c * math.cos(q2)
    return g.Kg2 - g.Kg1 * m12 / m11


def test_the_singular_set_is_where_the_issue_says(seed_params):
    assert abs(_b4(seed_params, Q2_STAR)) < 1e-12
    assert _b4(seed_params, 0.0) < 0 < _b4(seed_params, Q2_STAR + 0.05)


@pytest.mark.parametrize("name", ["sliding-torque", "sliding-pd"])
@pytest.mark.parametrize("x0", SINGULAR_STATES)
def test_sliding_laws_command_finite_values_on_the_singular_set(seed_params, name, x0):
    c = make_controller(name, seed_params)
    c.reset(0.0, x0[:2], x0[2:], 1e-3)
    cmd = c(0.0, x0[:2], x0[2:])
    assert all(math.isfinite(v) for v in cmd.waist)
    r = simulate(seed_params, make_controller(name, seed_params), x0, 1.0, tau_max=80.0)
    assert r.status != "diverged"
    assert np.all(np.isfinite(r.tau2)) and math.isfinite(r.max_abs_tau2) and r.max_abs_tau2 > 0
    assert np.all(np.isfinite(r.setpoints["q2_ref"]))


def test_the_guard_leaves_the_notes_example_alone(seed_params):
    """The demo's path passes within 1.6 % of b4(0); the guard floors |b4| at B4_GUARD = 0.5 %:
    the run is the unguarded law's (min |b4| along it stays above the floor)."""
    r = simulate(seed_params, make_controller("sliding-pd", seed_params), (0.05, 0, 0, 0), 6.0, tau_max=80.0)
    b4 = r.internals["b4"]
    assert np.min(np.abs(b4)) > 2 * B4_GUARD * abs(_b4(seed_params, 0.0))
    assert r.status == "balanced" and r.held_commands == 0


@njit(cache=True)
def _sweep(step, cm, gains, plant, states):
    """The law then the guard on every state: (raw non-finite commands, guarded non-finite, the
    largest |entry| per command slot after the guard)."""
    cs = np.zeros(CK.N_CSTATE)
    out = np.zeros(CK.N_OUT)
    last = np.zeros(MK.N_CMD)
    worst = np.zeros(MK.N_CMD)
    raw_bad = 0
    bad = 0
    for i in range(states.shape[0]):
        for j in range(CK.N_CSTATE):
            cs[j] = 0.0
        cs[0] = states[i, 1]  # a set-point integrator state from where the waist is
        CK.kernel_step(step, cm, gains, cs, 0.0, 1e-3, states[i, 0], states[i, 1], states[i, 2], states[i, 3], out)
        for j in range(MK.N_CMD):
            if not math.isfinite(out[j]):
                raw_bad += 1
                break
        MK.guard_command(plant, out, last)
        for j in range(MK.N_CMD):
            if not math.isfinite(out[j]):
                bad += 1
            worst[j] = max(worst[j], abs(out[j]))
    return raw_bad, bad, worst


def _random_states(n, seed=11):
    rng = np.random.default_rng(seed)
    x = np.column_stack([rng.uniform(-np.pi, np.pi, n), rng.uniform(-np.pi, np.pi, n),
                         rng.uniform(-100, 100, n), rng.uniform(-100, 100, n)])
    # and the singular set b4 = 0 itself, at every lean and rate
    k = n // 10
    x[:k, 1] = np.where(rng.random(k) < 0.5, Q2_STAR, -Q2_STAR)
    return x


@pytest.mark.parametrize("name", names(balance=None, compiled=True))
def test_no_controller_commands_a_non_finite_or_unbounded_value_on_a_million_states(seed_params, name):
    ctrl = make_controller(name, seed_params)
    law, cm, gains = ctrl.kernel
    plant = MK.plant_vector(seed_params)
    raw_bad, bad, worst = _sweep(law.functions[0], cm, gains, plant, _random_states(1_000_000))
    assert raw_bad == 0, f"{name}: {raw_bad} raw commands were non-finite"
    assert bad == 0
    g = abs(seed_params.d) + abs(seed_params.e)
    w = MK.CMD_WAIST
    assert worst[w + MK.S_TAU_FF] <= MK.COMMAND_TAU_PER_G * g
    assert worst[w + MK.S_Q_REF] <= math.pi and worst[w + MK.S_QD_REF] <= MK.COMMAND_QD_REF_MAX
    assert worst[w + MK.S_KP] <= MK.COMMAND_KP_PER_G * g and worst[w + MK.S_KV] <= MK.COMMAND_KV_PER_G * g


@pytest.mark.parametrize("name", names(balance=None))
def test_no_run_diverges_under_a_torque_limit(seed_params, name):
    """20 000 random starts (|q1| < pi/2, |q2| <= pi, rates up to 100 rad/s, a tenth on b4 = 0):
    with a torque limit nothing becomes non-finite — runs fall or hit limits, never diverge."""
    x = _random_states(20_000, seed=3)
    x[:, 0] = np.clip(x[:, 0] / 2.1, -1.5, 1.5)
    r = simulate_batch(seed_params, make_controller(name, seed_params), x, 0.3, SimulationOptions(tau_max=80.0))
    assert r.counts()["diverged"] == 0
    assert np.all(np.isfinite(r.max_abs_tau2)) and np.all(r.max_abs_tau2 <= 80.0)


class NaNController:
    """A controller gone wrong: NaN after a good start, then inf."""

    def __init__(self):
        self.k = 0

    def reset(self, *a):
        self.k = 0

    def __call__(self, t, q, qd):
        self.k += 1
        if self.k <= 3:
            return Command(0.0, 0.0, 0.0, 200.0, 20.0)
        return Command(math.nan if self.k % 2 else math.inf, math.nan, -math.inf, math.nan, 10.0)


def test_a_non_finite_command_is_held_and_reported_in_every_loop(seed_params):
    r = simulate(seed_params, NaNController(), (0.01, 0, 0, 0), 0.5)
    assert r.held_commands == len(r.t) - 3
    assert np.all(np.isfinite(r.tau2))
    # what was held is the last finite command: the waist PD at 0 with kp = 200
    assert np.all(r.setpoints["kp"][3:] == 200.0) and np.all(r.setpoints["q2_ref"] == 0.0)
    b = simulate_batch(seed_params, NaNController(), np.array([[0.01, 0, 0, 0]] * 3), 0.5)
    assert list(b.held_commands) == [r.held_commands] * 3 and b.summary()["held_commands"] == 3 * r.held_commands


@settings(max_examples=300, deadline=None)
@given(st.floats(allow_nan=True, allow_infinity=True), st.floats(allow_nan=True, allow_infinity=True),
       st.floats(allow_nan=True, allow_infinity=True), st.floats(min_value=0, max_value=1e4),
       st.one_of(st.floats(min_value=0, max_value=1e3), st.just(math.inf)))
def test_the_servo_never_outputs_a_non_finite_torque(tau_ff, q_ref, q, kp, tau_max):
    """The servo law, in the kernels and on a Command: a non-finite torque is no torque, any
    finite one is clipped to the limit."""
    plant = MK.plant_vector(AcrobotParams.seed_example(), tau_max=tau_max)
    cmd = MK.command_vector(tau_ff, q_ref, 0.0, kp, 1.0)
    tau = MK.servo_torque(plant, cmd, q, 0.0)
    assert math.isfinite(tau) and abs(tau) <= tau_max
    assert Command(tau_ff, q_ref, 0.0, kp, 1.0).torque(q, 0.0, tau_max) == tau
