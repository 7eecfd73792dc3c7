"""Both nodes as real processes over a real DDS bus (loopback, each test on its own ROS domain):
lockstep equality with the in-process run on the acrobot; the 3D Atlas balancing from 0.01 rad;
the watchdog (the simulator killed mid-run, NaN and stale states); bad parameters of a real
process. Skipped, with the reason, without the ROS 2 wheels (CI has them: the ``ros`` extra is in
``[test]``)."""

from __future__ import annotations

import json
import math
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import atlas_balance as ab
from atlas_balance.ros import find_rclpy, isolated_environment

# real ROS 2 processes (7-10 s each): slow-marked, run by .ci/run's second pass
pytestmark = [pytest.mark.skipif(find_rclpy() is None,
                                 reason="the ROS 2 wheels are not installed (pip install 'atlas-balance[ros]')"),
              pytest.mark.slow]

HERE = Path(__file__).resolve().parent
PY = [sys.executable, "-m", "atlas_balance", "ros"]
_rng = random.Random(os.getpid())


def ros_env():
    """A domain of its own for each test (1..200), discovery on this machine only."""
    env = isolated_environment(_rng.randint(1, 200))
    env["PYTHONPATH"] = os.pathsep.join([str(HERE.parent)] + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p])
    return env


def stop(proc, sig=signal.SIGTERM, timeout=20):
    if proc.poll() is None:
        proc.send_signal(sig)
    try:
        return proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        return proc.communicate()


@pytest.mark.parametrize("estimator", ["none", "kf"])
def test_lockstep_over_ros_equals_the_in_process_run(tmp_path, estimator):
    """Also behind the estimator: the node's (estimation.Estimated, the whole robot's settings)
    and the compiled loop's (simulation.kernels.estimate) are one filter."""
    from atlas_balance.estimation import ROBOT

    out = tmp_path / "run.npz"
    r = subprocess.run(PY + ["demo", "--lockstep", "--lean", "0.05", "--duration", "0.5", "--out", str(out), "--json",
                             "--estimator", estimator], env=ros_env(), capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    rep = json.loads(r.stdout)
    p = ab.AcrobotParams.seed_example()
    ref = ab.simulate(p, ab.make_controller("sliding-pd", p), x0=(0.05, 0, 0, 0), duration=0.5,
                      estimator=ROBOT if estimator == "kf" else "none")
    run = np.load(out)
    assert rep["status"] == ref.status
    assert run["q"].shape == ref.q.shape
    assert np.max(np.abs(run["q"] - ref.q)) <= 1e-9 and np.max(np.abs(run["qd"] - ref.qd)) <= 1e-9
    assert rep["holds_received"] == 0 and rep["commands_received"] >= 501
    assert rep["latency_ms"]["p50"] > 0


@pytest.mark.slow
def test_3d_atlas_balances_from_a_lean_over_ros(atlas_urdf, mujoco, tmp_path):
    """Lockstep over ROS with the pelvis IMU, against the in-process 3D loop measuring q1 the
    same way: the same status and trajectories within 1e-6 rad."""
    out = tmp_path / "atlas.npz"
    r = subprocess.run(PY + ["demo", "--urdf", str(atlas_urdf), "--lockstep", "--lean", "0.01", "--duration", "6",
                             "--out", str(out), "--json"], env=ros_env(), capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr
    rep = json.loads(r.stdout)
    assert rep["status"] == "balanced", rep
    from atlas_balance.atlas.sim import AtlasBalance

    # the node runs behind the estimator by default (--estimator auto: a robot's sensors), as here
    ref = AtlasBalance(atlas_urdf).run("sliding-pd", lean=0.01, duration=6.0, lean_source="imu", estimator="kf")
    assert ref.status == "balanced"
    run = np.load(out)
    n = min(len(ref.t), len(run["t"]))
    assert np.max(np.abs(run["q"][:n] - ref.q[:n])) < 1e-6


def test_watchdog_holds_when_the_simulator_dies():
    env = ros_env()
    ctrl = subprocess.Popen(PY + ["controller", "--params", "seed-example", "--use-sim-time", "--period", "0.001",
                                  "--timeout", "0.05"], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    sim = subprocess.Popen(PY + ["sim", "--params", "seed-example", "--duration", "60"], env=env,
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    probe = None
    try:
        probe = subprocess.Popen([sys.executable, str(HERE / "ros_probe.py"), "listen", "60"], env=env,
                                 stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        # wait until the probe itself has heard the loop's commands: on a loaded machine its own
        # discovery can take longer than the controller's first 'running' report
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and sim.poll() is None:
            if _first_command(probe, 1.0):
                break
        time.sleep(1.0)
        sim.kill()  # mid-run, no goodbye
        _, s_err = sim.communicate()
        time.sleep(3.0)  # the watchdog's holds (every period after 0.05 s of silence): 1 s was too short on a loaded machine
        p_out, _ = stop(probe, signal.SIGINT)
    finally:
        if sim.poll() is None:
            sim.kill()
        c_out, c_err = stop(ctrl)
    cmds = json.loads(p_out)["commands"] if p_out.strip().startswith("{") else _lines_json(p_out)
    assert any(c["label"].startswith("stamp=") for c in cmds), f"the loop never ran: {s_err[-800:]!r} {c_err[-800:]!r}"
    # the commands' writer keeps only its latest sample (depth 1): a listener stalled under load
    # gets the last of the holds, so the listener checks the last one and the node counts them
    last_loop = max(i for i, c in enumerate(cmds) if c["label"].startswith("stamp="))
    tail = cmds[last_loop + 1:]
    assert tail and all(c["label"] == "hold" for c in tail), cmds[-5:]
    for c in tail:
        pos, vel, eff, kp, kv = c["data"]
        assert (vel, eff, kp) == (0.0, 0.0, 0.0) and kv > 0
    assert "holding back_bkx: no fresh state" in c_err
    totals = json.loads(c_err.split("atlas-balance ros controller totals: ")[-1].splitlines()[0])
    assert totals["holds"] >= 20  # every half timeout (25 ms) for the 3 s after the kill, at least 20


@pytest.mark.parametrize("sig, code, interface", [(signal.SIGTERM, 143, "pd"), (signal.SIGINT, 2, "pd"),
                                                   (signal.SIGTERM, 143, "effort"), (signal.SIGTERM, 143, "position")])
def test_a_stopped_controller_sends_a_hold_last_then_nothing(sig, code, interface):
    """SIGTERM (exit 143) and Ctrl-C (exit 2, the command line's rule) while commanding: the last
    command on the topic is the interface's hold (pd: damping only; effort: zero torque;
    position: the measured position), and the states that keep coming get nothing."""
    env = ros_env()
    # SIGINT as a terminal delivers it: a test run started in the background (as .ci/run starts
    # the slow tests) hands its children SIGINT ignored, and Ctrl-C would then not stop the node
    ctrl = subprocess.Popen(PY + ["controller", "--params", "seed-example", "--period", "0.005", "--timeout", "0.2",
                                  "--command-interface", interface],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    probe = subprocess.Popen([sys.executable, str(HERE / "ros_probe.py"), "stream", "60"], env=env,
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and not _first_command(probe, 1.0):
            pass
        time.sleep(0.5)
        t_stop = time.monotonic()
        c_out, c_err = stop(ctrl, sig)
        time.sleep(1.0)  # the states go on: nothing must answer them
        p_out, _ = stop(probe, signal.SIGINT)
    finally:
        for p in (ctrl, probe):
            if p.poll() is None:
                p.kill()
    assert ctrl.returncode == code, c_err[-3000:]
    cmds = json.loads(p_out)["commands"]
    assert any(c["label"].startswith("stamp=") for c in cmds), f"the loop never ran: {c_err[-800:]!r}"
    last = cmds[-1]
    seen = f"last commands {cmds[-3:]!r}, stopped at {t_stop}, controller: {c_err[-1500:]!r}"
    assert last["label"] == "hold", seen
    if interface == "pd":
        pos, vel, eff, kp, kv = last["data"]
        assert (vel, eff, kp) == (0.0, 0.0, 0.0) and kv > 0 and pos == pytest.approx(0.01), seen
    else:  # one value: the measured position, or no torque
        assert all(len(c["data"]) == 1 for c in cmds), seen
        assert last["data"] == ([0.0] if interface == "effort" else [pytest.approx(0.01)]), seen
    assert last["t"] >= t_stop and "no more commands" in c_err, seen


@pytest.mark.parametrize("transition", ["TRANSITION_DEACTIVATE", "TRANSITION_ACTIVE_SHUTDOWN"])
def test_a_lifecycle_stop_sends_a_hold_last_then_nothing(transition):
    """Deactivate or shut down an active node: the transition succeeds, its last command is a
    hold, and the 1 s of states after it get nothing."""
    env = ros_env()
    ctrl = subprocess.Popen(PY + ["controller", "--params", "seed-example", "--period", "0.005", "--timeout", "0.2"],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        probe = subprocess.run([sys.executable, str(HERE / "ros_probe.py"), "stream", "1.0", "--transition",
                                transition], env=env, capture_output=True, text=True, timeout=180)
    finally:
        _, c_err = stop(ctrl)
    assert probe.returncode == 0, probe.stderr
    out = json.loads(probe.stdout)
    assert out["activated"] is True, c_err[-800:]
    cmds = out["commands"]
    assert any(c["label"].startswith("stamp=") for c in cmds), f"the loop never ran: {c_err[-800:]!r}"
    assert cmds[-1]["label"] == "hold" and cmds[-1]["data"][1:4] == [0.0, 0.0, 0.0]
    assert [c["label"] for c in cmds if c["phase"] == "after"] in ([], ["hold"])
    assert "no more commands" in c_err


def _stream(ctrl_args, seconds, *probe_args):
    """The controller (ctrl_args) fed `ros_probe.py stream` for ``seconds`` after its first
    command: (the commands recorded, the controller's stderr)."""
    env = ros_env()
    ctrl = subprocess.Popen(PY + ["controller", "--params", "seed-example", "--timeout", "0.2"] + ctrl_args,
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        probe = subprocess.run([sys.executable, str(HERE / "ros_probe.py"), "stream", str(seconds), *probe_args],
                               env=env, capture_output=True, text=True, timeout=180)
    finally:
        _, c_err = stop(ctrl)
    assert probe.returncode == 0, probe.stderr
    return json.loads(probe.stdout)["commands"], c_err


def test_wiring_that_forgives_another_driver_and_another_publisher():
    """An IMU stamped 0.3 ms off the joints (another driver) pairs within the default tolerance,
    and a second /joint_states publisher of an arm joint at 20 Hz is ignored: commands, no holds
    (a hold per arm message would restart the controller each time)."""
    cmds, c_err = _stream(["--period", "0.005"], 2.0, "--imu-offset-us", "300", "--arm-joints")
    after = [c for c in cmds if c["phase"] == "stream"]
    answered = sum(c["label"].startswith("stamp=") for c in after)
    holds = sum(c["label"] == "hold" for c in after)
    assert answered > 200 and holds <= 1, (answered, holds, c_err[-800:])
    assert '"ignored": ' in c_err and '"ignored": 0' not in c_err


def test_pairing_that_fails_says_what_to_set():
    cmds, c_err = _stream(["--period", "0.005", "--pair-tolerance", "0.0001"], 1.0, "--imu-offset-us", "300")
    assert not any(c["label"].startswith("stamp=") for c in cmds)
    assert "apart, more than --pair-tolerance 0.1 ms" in c_err and "set --pair-tolerance" in c_err


def test_the_control_period_is_the_median_of_jittered_stamps():
    """500 Hz states with +-0.1 ms of stamp jitter and no --period: the period the node logs is
    2 ms within 5 % (one interval alone can be off by 0.2 ms; the median of 20, std about 0.02 ms,
    stays within 0.1 ms but for a 4-sigma draw)."""
    import re

    cmds, c_err = _stream([], 1.0, "--rate-hz", "500", "--jitter-us", "100")
    m = re.search(r"control period ([0-9.]+) ms", c_err)
    assert m, c_err[-800:]
    assert float(m.group(1)) == pytest.approx(2.0, rel=0.05)
    assert any(c["label"].startswith("stamp=") for c in cmds)


@pytest.mark.parametrize("ctrl_args, sim_args, says", [
    (["--period", "0.001"], [], "start the controller with --use-sim-time"),
    (["--use-sim-time"], ["--lockstep"], "declare --period"),
])
def test_a_mismatched_clock_or_period_says_what_to_set(ctrl_args, sim_args, says):
    """A controller on the wall clock facing the simulator's sim time holds and says to set
    --use-sim-time; one measuring its period from the stamps facing a lockstep simulator (which
    re-sends one state until it is answered) says to declare --period."""
    env = ros_env()
    ctrl = subprocess.Popen(PY + ["controller", "--params", "seed-example", "--timeout", "0.2"] + ctrl_args,
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        sim = subprocess.run(PY + ["sim", "--params", "seed-example", "--duration", "1"] + sim_args, env=env,
                             capture_output=True, text=True, timeout=180)
    finally:
        _, c_err = stop(ctrl)
    assert says in c_err, (sim.stderr[-500:], c_err[-1500:])


def _lines_json(text):
    raise AssertionError(f"the probe printed no JSON: {text[-500:]!r}")


def _first_command(probe, timeout) -> bool:
    """Whether the probe has reported its first command (a blocking read of its stderr, at most
    ``timeout`` s)."""
    import select

    r, _, _ = select.select([probe.stderr], [], [], timeout)
    return bool(r) and "first command" in probe.stderr.readline()


def test_nan_and_stale_states_are_answered_with_holds_and_a_warning():
    env = ros_env()
    ctrl = subprocess.Popen(PY + ["controller", "--params", "seed-example", "--period", "0.005", "--timeout", "0.2"],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        probe = subprocess.run([sys.executable, str(HERE / "ros_probe.py"), "feed"], env=env, capture_output=True,
                               text=True, timeout=180)
    finally:
        _, c_err = stop(ctrl)
    assert probe.returncode == 0, probe.stderr
    cmds = json.loads(probe.stdout)["commands"]
    by = {}
    for c in cmds:
        by.setdefault(c["phase"], []).append(c)
    assert any(c["label"].startswith("stamp=") for c in by.get("good", [])), "no command for good states"
    for phase, warning in (("nan", "back_bkx position nan is not finite"), ("stale", "older than")):
        holds = [c for c in by.get(phase, []) if c["label"] == "hold"]
        assert holds, f"no hold after the {phase} state"
        assert holds[0]["data"][1:4] == [0.0, 0.0, 0.0] and holds[0]["data"][4] > 0
        assert holds[0]["data"][0] == pytest.approx(0.01)  # the last measured back_bkx
        assert warning in c_err
    # good states again: the controller resumes (reset from the measured state)
    assert any(c["label"].startswith("stamp=") for c in by.get("good3", []))
    # a state stamped 2 s ahead is refused with a hold, and locks the good states after it out of nothing
    assert [c["label"] for c in by.get("future", [])][:1] == ["hold"] and "ahead of the node clock" in c_err
    good4 = by.get("good4", [])
    assert sum(c["label"].startswith("stamp=") for c in good4) > 0.8 * len(good4) > 0
    silence = by.get("silence", [])
    assert silence and silence[-1]["label"] == "hold" and "no fresh state" in c_err


def _feed(ctrl_args, *probe_args):
    env = ros_env()
    ctrl = subprocess.Popen(PY + ["controller", "--params", "seed-example"] + ctrl_args,
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        probe = subprocess.run([sys.executable, str(HERE / "ros_probe.py"), "feed", *probe_args], env=env,
                               capture_output=True, text=True, timeout=180)
    finally:
        _, c_err = stop(ctrl)
    assert probe.returncode == 0, probe.stderr
    out = json.loads(probe.stdout)
    by = {}
    for c in out["commands"]:
        by.setdefault(c["phase"], []).append(c)
    return out, by, c_err


def test_inactive_node_commands_nothing_until_a_lifecycle_manager_activates_it():
    out, by, _ = _feed(["--inactive", "--period", "0.005", "--timeout", "0.2"], "--activate")
    assert out["activated"] is True
    assert by.get("inactive", []) == []  # states arrived, nothing was commanded
    assert any(c["label"].startswith("stamp=") for c in by.get("good", []))


def test_timer_mode_commands_at_its_rate():
    """--rate 50 on the wall clock while states come at 200 Hz: about 50 commands a second."""
    _, by, _ = _feed(["--rate", "50", "--timeout", "0.2"])
    n = sum(c["label"].startswith("stamp=") for c in by.get("good", []))  # the 1 s phase
    assert 25 <= n <= 60, n


def test_bad_parameters_of_a_real_process_exit_2_with_one_line():
    r = subprocess.run(PY + ["controller", "--params", "seed-example", "--rate", "0"], env=ros_env(),
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == ["atlas-balance: error: argument --rate: '0' must be a finite number > 0"]


def test_parameters_are_set_live_and_refused_in_their_words():
    """In a namespace (-r __ns:=/robot1): a gain set live changes the commands (kp is the
    stiffness sent), a live hold_damping the watchdog's holds; a read-only setting,
    use_sim_time, a gain and a setting out of their rules are refused with words that say why;
    get_parameters reads back what was set."""
    env = ros_env()
    ctrl = subprocess.Popen(PY + ["controller", "--params", "seed-example", "--estimator", "none",
                                  "--ros-args", "-r", "__ns:=/robot1", "-p", "timeout:=0.03"],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        probe = subprocess.run([sys.executable, str(HERE / "ros_probe.py"), "params", "--ns", "/robot1"], env=env,
                               capture_output=True, text=True, timeout=180)
    finally:
        c_out, c_err = stop(ctrl)
    assert probe.returncode == 0, probe.stderr
    rep = json.loads(probe.stdout)
    res, got = rep["results"], rep["parameters"]
    by = {}
    for c in rep["commands"]:
        by.setdefault(c["phase"], []).append(c)
    from atlas_balance.controllers import default_gains

    default_kp = default_gains("sliding-pd", ab.AcrobotParams.seed_example())["kp"]
    before = [c for c in by["before"] if c["label"].startswith("stamp=")]
    after = [c for c in by["after kp"] if c["label"].startswith("stamp=")]
    assert before and after, sorted(by)
    # the stiffness sent is kp (the first commands: the change may land before the probe hears its answer)
    assert before[0]["data"][3] == pytest.approx(default_kp)
    assert after[-1]["data"][3] == pytest.approx(3000.0)
    assert all(r["successful"] for k, r in res.items() if k in ("kp=3000.0", "hold_damping=123.0", "timeout=0.05"))
    assert res["lean_source=ankle"] == {"successful": False, "reason": "Trying to set a read-only parameter: lean_source."}
    assert not res["use_sim_time=True"]["successful"] and "read when the node starts" in res["use_sim_time=True"]["reason"]
    assert res["kv=-1.0"] == {"successful": False, "reason": "gain kv=-1.0 must be >= 0"}
    assert res["timeout=0.0"] == {"successful": False, "reason": "timeout=0.0 must be a finite number > 0"}
    assert not res["nope=1.0"]["successful"]
    assert got == {"kp": 3000.0, "hold_damping": 123.0, "timeout": 0.05, "lean_source": "imu", "use_sim_time": False,
                   "controller": "sliding-pd"}
    holds = [c for c in by["silence"] if c["label"] == "hold"]
    assert holds and all(c["data"][4] == pytest.approx(123.0) for c in holds)  # the hold's damping, set live
    assert "robot1.atlas_balance_controller" in c_err  # the node is in the namespace


def test_a_namespaced_controller_balances_the_namespaced_simulator():
    """-r __ns:=/robot1 on both nodes: the relative topics meet under /robot1 (lockstep, so
    nothing else could have answered the simulator)."""
    from atlas_balance.cli.ros_cmd import run_pair

    ns = ["--ros-args", "-r", "__ns:=/robot1"]
    report = run_pair(PY + ["controller", "--params", "seed-example", "--use-sim-time", "--period", "0.001",
                            "--timeout", "1.0"] + ns,
                      PY + ["sim", "--params", "seed-example", "--lockstep", "--duration", "0.3", "--json"] + ns,
                      ros_env(), timeout=300)
    assert report["upright"] and report["status"] in ("balanced", "unsettled"), report  # 0.3 s: upright, settling
    assert report["commands_received"] >= 301 and report["holds_received"] == 0
    assert report["controller_exit"] == 143


@pytest.mark.parametrize("ros_args, says", [
    (["-p", "timeout:=0.0"], "timeout=0.0 must be a finite number > 0"),
    (["-p", "timeout:=1"], "expecting type 'DOUBLE'"),
    (["-p", "kpp:=1.0"], "'kpp' is not a parameter of atlas_balance_controller"),
    (["-p", "lean_source:=foot"], "lean_source='foot' must be one of imu, ankle"),
    (["--bogus"], "unknown ROS argument(s) --bogus"),
    (["-p", "timeout"], "must be NAME:=VALUE"),
])
def test_a_bad_ros_argument_exits_2_with_one_line_before_anything_is_commanded(ros_args, says):
    r = subprocess.run(PY + ["controller", "--params", "seed-example", "--ros-args", *ros_args], env=ros_env(),
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("atlas-balance: error: ") and says in lines[0], r.stderr


def test_diagnostics_and_a_stamped_status_report_the_loop():
    """/diagnostics once a second (OK while every state is commanded, the counts and latency as
    key-values) and one ~/status message per command or hold, stamped with the state it answers,
    carrying the measured state, the estimate and the command sent."""
    env = ros_env()
    ctrl = subprocess.Popen(PY + ["controller", "--params", "seed-example"], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        probe = subprocess.run([sys.executable, str(HERE / "ros_probe.py"), "stream", "3", "--observe"], env=env,
                               capture_output=True, text=True, timeout=180)
    finally:
        stop(ctrl)
    assert probe.returncode == 0, probe.stderr
    rep = json.loads(probe.stdout)
    diags = [d["status"][0] for d in rep["diagnostics"] if d["status"]]
    assert len(diags) >= 2, rep["diagnostics"]
    last = diags[-1]
    assert last["name"] == "/atlas_balance_controller: back_bkx balance"
    assert last["level"] == 0 and last["message"] == "running: commanding every state", last
    v = last["values"]
    assert v["phase"] == "running" and v["watchdog"] == "fresh" and v["controller"] == "sliding-pd"
    assert 150 < float(v["rate hz"]) < 250 and float(v["latency p50 ms"]) > 0
    commands = {parse_stamp(c["label"]): c["data"] for c in rep["commands"] if c["label"].startswith("stamp=")}
    status = {s["stamp"]: s for s in rep["status"] if s["why"] == "command"}
    assert len(commands) > 300 and set(commands) <= set(status), "a status for every command, with its stamp"
    for stamp, data in commands.items():
        f = status[stamp]["fields"]
        assert [f[k] for k in ("position", "velocity", "effort", "stiffness", "damping")] == pytest.approx(data)
        assert f["q1"] == pytest.approx(0.005) and f["q2"] == pytest.approx(-0.01)  # the probe's state, mapped
        assert f["q1_sd"] > 0 and math.isfinite(f["sigma"])
    holds = [s for s in rep["status"] if s["why"].startswith("hold: ")]
    assert holds and holds[0]["why"] == "hold: measuring the control period from the state stamps"


def parse_stamp(label):
    sec, ns = label[len("stamp="):].split(".")
    return int(sec) * 10**9 + int(ns)


def test_the_simulator_serves_a_ros_viewer(atlas_urdf, mujoco):
    """What robot_state_publisher and RViz need: /joint_states reliable (their default QoS, which
    a best-effort publisher does not serve), /robot_description latched (a late subscriber gets
    the URDF), and the pelvis pose in the world frame."""
    env = ros_env()
    viewer = subprocess.Popen([sys.executable, str(HERE / "ros_probe.py"), "viewer", "120"], env=env,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        sim = subprocess.run(PY + ["sim", "--urdf", str(atlas_urdf), "--duration", "0.3", "--json"], env=env,
                             capture_output=True, text=True, timeout=300)
        time.sleep(0.5)
    finally:
        v_out, v_err = stop(viewer, signal.SIGINT)
    assert sim.returncode == 0, sim.stderr
    seen = json.loads(v_out)["viewer"]
    # a reliable reader of a best-effort writer gets nothing; this one keeps the last one, so a
    # viewer slowed by a loaded machine gets fewer than the 300 states sent, but it gets them
    assert seen["joint_states"] >= 10
    assert seen["description"].startswith("<?xml") and seen["description_chars"] == len(atlas_urdf.read_text())
    frame, x, y, z, w = seen["last_pose"]
    assert seen["poses"] >= 10 and frame == "world" and 0.7 < z < 1.1 and abs(w) > 0.9  # standing, upright


@pytest.mark.parametrize("interface", ["effort", "position"])
def test_each_stock_ros2_control_interface_balances_the_robot(interface):
    """The node's output for a JointGroupEffortController (the servo computed in the node) and
    for a JointGroupPositionController (the set-point, tracked by the joint's own servo): the
    simulator applying it as that hardware would balances the acrobot from the demo's lean."""
    r = subprocess.run(PY + ["demo", "--lockstep", "--duration", "3", "--command-interface", interface, "--json"],
                       env=ros_env(), capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    rep = json.loads(r.stdout)
    assert rep["status"] == "balanced" and rep["holds_received"] == 0 and rep["commands_received"] >= 3001, rep


def test_a_params_file_sets_the_parameters_and_is_held_to_their_rules(tmp_path):
    """--ros-args --params-file: a gain in it is the stiffness the node sends; a bad value in it
    exits 2 naming it, before anything is commanded."""
    good, bad = tmp_path / "good.yaml", tmp_path / "bad.yaml"
    good.write_text("atlas_balance_controller:\n  ros__parameters:\n    kp: 3100.0\n    timeout: 0.05\n")
    bad.write_text("/**:\n  ros__parameters:\n    timeout: 0.0\n")
    r = subprocess.run(PY + ["controller", "--params", "seed-example", "--ros-args", "--params-file", str(bad)],
                       env=ros_env(), capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and r.stderr.strip().splitlines() == [
        "atlas-balance: error: timeout=0.0 must be a finite number > 0"], r.stderr
    env = ros_env()
    ctrl = subprocess.Popen(PY + ["controller", "--params", "seed-example", "--ros-args", "--params-file", str(good)],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        probe = subprocess.run([sys.executable, str(HERE / "ros_probe.py"), "stream", "2"], env=env,
                               capture_output=True, text=True, timeout=180)
    finally:
        stop(ctrl)
    cmds = [c for c in json.loads(probe.stdout)["commands"] if c["label"].startswith("stamp=")]
    assert cmds and all(c["data"][3] == 3100.0 for c in cmds)


def test_joint_states_split_across_publishers_are_merged():
    """The stance ankle and back_bkx in separate /joint_states messages (legs and torso from two
    drivers, one stamp): every state is commanded, no hold after the period is measured."""
    env = ros_env()
    ctrl = subprocess.Popen(PY + ["controller", "--params", "seed-example", "--period", "0.005"], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        probe = subprocess.run([sys.executable, str(HERE / "ros_probe.py"), "stream", "2", "--split-joints"], env=env,
                               capture_output=True, text=True, timeout=180)
    finally:
        stop(ctrl)
    cmds = json.loads(probe.stdout)["commands"]
    answered = [c for c in cmds if c["label"].startswith("stamp=")]
    first = next(i for i, c in enumerate(cmds) if c["label"].startswith("stamp="))
    assert len(answered) > 300 and all(c["label"] != "hold" for c in cmds[first:]), cmds[-5:]


def test_one_node_through_a_cleanup_and_configure_cycle():
    """The controller is one node: deactivate, clean up, configure and activate again succeed,
    no second node appears (the hot path is the node's own, made once), and the commands resume
    after the new activation (the controller restarted from the measured state)."""
    env = ros_env()
    ctrl = subprocess.Popen(PY + ["controller", "--params", "seed-example", "--period", "0.005"], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        probe = subprocess.run([sys.executable, str(HERE / "ros_probe.py"), "cycle"], env=env,
                               capture_output=True, text=True, timeout=180)
    finally:
        stop(ctrl)
    assert probe.returncode == 0, probe.stderr
    rep = json.loads(probe.stdout)
    cyc = rep["cycle"]
    assert all(cyc[k] for k in ("TRANSITION_DEACTIVATE", "TRANSITION_CLEANUP", "TRANSITION_CONFIGURE",
                                "TRANSITION_ACTIVATE")), cyc
    assert [n for n in cyc["nodes"] if "atlas_balance_controller" in n] == ["/atlas_balance_controller"], cyc
    by = {}
    for c in rep["commands"]:
        by.setdefault(c["phase"], []).append(c)
    assert not [c for c in by.get("TRANSITION_CLEANUP", []) + by.get("TRANSITION_CONFIGURE", [])]  # inactive
    assert sum(c["label"].startswith("stamp=") for c in by["TRANSITION_ACTIVATE"]) > 20
