"""The controller node's decisions, as plain code testable without rclpy: message validation,
pairing of /joint_states with /imu/data by stamp, the watchdog, and the loop statistics.

Stamps are integer nanoseconds (``sec * 10**9 + nanosec`` of a ``builtin_interfaces/Time``), so
equality of stamps is exact.
"""

from __future__ import annotations

import math
import re
from dataclasses import asdict, dataclass, field

from ..identification.mapping import WAIST_JOINT, WaistCommand, acrobot_state, lean_from_ankle, lean_from_imu
from ..model.params import RobotTerms

NS = 1_000_000_000
#: a quaternion whose norm differs from 1 by more than this is rejected
QUAT_TOL = 1e-3
#: |rate| beyond this [rad/s] is not a measurement (back_bkx's URDF limit is 12 rad/s)
MAX_RATE = 100.0


#: s: the default pair tolerance of /joint_states and /imu/data stamps: an IMU and the joints
#: read by separate drivers on one clock are stamped this close (the simulator's are equal). It
#: must stay under half a control period, or a state pairs with the other stream's previous
#: message: 0.4 ms serves feeds up to 1.25 kHz
PAIR_TOLERANCE = 4e-4
#: stamp intervals whose median is the control period when none is declared (one interval
#: alone is as far off as one late or early stamp makes it)
PERIOD_SAMPLES = 20


def control_period(stamps) -> float:
    """The control period [s] from state stamps [ns]: the median of their intervals (robust to one
    late or early stamp); ValueError for fewer than two stamps or a non-positive median."""
    st = sorted(int(s) for s in stamps)
    if len(st) < 2:
        raise ValueError("the control period needs at least two stamps")
    gaps = sorted(b - a for a, b in zip(st, st[1:]))
    n = len(gaps)
    med = gaps[n // 2] if n % 2 else 0.5 * (gaps[n // 2 - 1] + gaps[n // 2])
    if not med > 0:
        raise ValueError(f"the stamps' median interval is {med} ns")
    return med / NS


def needs_joints(terms: RobotTerms, names) -> bool:
    """Whether a JointState carries any joint the controller reads (the stance ankle roll,
    back_bkx): one without (another publisher's, an arm at 20 Hz) is none of its business."""
    names = set(names)
    return terms.ankle_joint in names or WAIST_JOINT in names


@dataclass(frozen=True)
class ControllerConfig:
    """The node's settings (validated by the command before rclpy starts)."""

    lean_source: str = "imu"
    rate: float | None = None  # Hz: timer mode; None: event-driven
    period: float | None = None  # s: declared control period (None: the median interval of the first stamps)
    timeout: float = 0.02  # s: watchdog, steady clock
    max_age: float | None = None  # s: a state older than this (node clock) is stale (None: = timeout)
    pair_tolerance: float = PAIR_TOLERANCE  # s: joint_states/imu stamps this close are a pair
    hold_damping: float = 0.0  # N m s/rad
    use_sim_time: bool = False
    inactive: bool = False
    duration: float | None = None  # s of steady time, then the node stops (None: until stopped)
    # relative: in the node's namespace (--ros-args -r __ns:=/robot1); the root's gives /joint_states
    joint_states_topic: str = "joint_states"
    imu_topic: str = "imu/data"
    command_topic: str = "back_bkx_controller/commands"
    feed_forward: bool = True
    command_interface: str = "pd"  # COMMAND_INTERFACES: what the robot's ros2_control controller takes
    # the joint's own position servo (command_interface position): stiffness [N m/rad], damping [N m s/rad]
    position_stiffness: float = 1.0
    position_damping: float = 0.0


def stamp_ns(sec: int, nanosec: int) -> int:
    return int(sec) * NS + int(nanosec)


@dataclass(frozen=True)
class JointSample:
    """The joints the controller needs, from one /joint_states message."""

    stamp: int
    bkx: float
    bkx_dot: float
    akx: float
    akx_dot: float


@dataclass(frozen=True)
class ImuSample:
    stamp: int
    quat: tuple  # (w, x, y, z)
    omega: tuple  # body frame, rad/s


class Rejected(Exception):
    """A message that must not reach the controller; ``reason`` names why (the warning)."""

    def __init__(self, reason: str):
        super().__init__(reason)
        self.reason = reason


def _angle(name, v):
    if not math.isfinite(v):
        raise Rejected(f"{name} position {v!r} is not finite")
    if abs(v) > math.pi:
        raise Rejected(f"{name} position {v!r} is beyond +-pi")
    return float(v)


def _rate(name, v):
    if not math.isfinite(v):
        raise Rejected(f"{name} velocity {v!r} is not finite")
    if abs(v) > MAX_RATE:
        raise Rejected(f"{name} velocity {v!r} is beyond +-{MAX_RATE:g} rad/s")
    return float(v)


def joint_sample(terms: RobotTerms, stamp: int, names, positions, velocities) -> JointSample:
    """Validate a JointState's content: the stance ankle roll and back_bkx present with a finite
    position within +-pi and a finite velocity (within +-MAX_RATE); Rejected otherwise."""
    names = list(names)
    want = (terms.ankle_joint, WAIST_JOINT)
    missing = [n for n in want if n not in names]
    if missing:
        raise Rejected(f"/joint_states lacks {', '.join(missing)}")
    return joint_sample_of(want, stamp, names, positions, velocities)


class JointMerger:
    """/joint_states merged by name: the stance ankle roll and back_bkx may come in separate
    messages (legs and torso read by separate drivers, or one joint per message). A message with
    both is a sample at once; one with only one of them is kept, and makes a sample with the
    other's latest reading when their stamps are within ``tolerance_ns`` (the sample's stamp is the
    later one); until then nothing (no hold). Each joint is validated as :func:`joint_sample`
    validates it (Rejected)."""

    def __init__(self, terms: RobotTerms, tolerance_ns: int = 0):
        self.want = (terms.ankle_joint, WAIST_JOINT)
        self.tol = int(tolerance_ns)
        self.latest: dict[str, tuple[int, float, float]] = {}
        self.merged = 0  # samples made of two messages

    def add(self, stamp: int, names, positions, velocities) -> JointSample | None:
        names = list(names)
        present = [n for n in self.want if n in names]
        if len(present) == 2:
            s = joint_sample_of(self.want, stamp, names, positions, velocities)
            self.latest[self.want[0]] = (stamp, s.akx, s.akx_dot)
            self.latest[WAIST_JOINT] = (stamp, s.bkx, s.bkx_dot)
            return s
        if not present:
            return None
        _check_lengths(names, positions, velocities)
        (name,) = present
        i = names.index(name)
        self.latest[name] = (stamp, _angle(name, positions[i]), _rate(name, velocities[i]))
        other = self.want[1] if name == self.want[0] else self.want[0]
        if other not in self.latest or abs(self.latest[other][0] - stamp) > self.tol:
            return None
        (sa, pa, va), (sb, pb, vb) = self.latest[self.want[0]], self.latest[self.want[1]]
        self.merged += 1
        return JointSample(max(sa, sb), pb, vb, pa, va)


def _check_lengths(names, positions, velocities) -> None:
    if len(positions) != len(names):
        raise Rejected(f"/joint_states has {len(names)} names but {len(positions)} positions")
    if len(velocities) != len(names):
        raise Rejected(f"/joint_states has {len(names)} names but {len(velocities)} velocities "
                       "(the controller needs the joint rates)")


def joint_sample_of(want, stamp, names, positions, velocities) -> JointSample:
    _check_lengths(names, positions, velocities)
    i, j = names.index(want[0]), names.index(want[1])
    return JointSample(stamp, _angle(WAIST_JOINT, positions[j]), _rate(WAIST_JOINT, velocities[j]),
                       _angle(want[0], positions[i]), _rate(want[0], velocities[i]))


def imu_sample(stamp: int, quat_wxyz, omega) -> ImuSample:
    """Validate an Imu's orientation (finite, unit within QUAT_TOL) and angular velocity."""
    q = tuple(float(v) for v in quat_wxyz)
    if not all(math.isfinite(v) for v in q):
        raise Rejected(f"/imu/data orientation {q!r} is not finite")
    n = math.sqrt(sum(v * v for v in q))
    if abs(n - 1.0) > QUAT_TOL:
        raise Rejected(f"/imu/data orientation has norm {n:.6g}, not a unit quaternion")
    w = tuple(float(v) for v in omega)
    for v in w:
        _rate("/imu/data angular_velocity", v)
    return ImuSample(stamp, tuple(v / n for v in q), w)


def measured_state(terms: RobotTerms, joints: JointSample, imu: ImuSample | None, lean_source: str):
    """(q1, q2, q1_dot, q2_dot) of a validated pair; the lean from the IMU or the ankle."""
    if lean_source == "imu":
        if imu is None:
            raise Rejected("no /imu/data for the imu lean source")
        theta, theta_dot = lean_from_imu(imu.quat, imu.omega, terms.imu_reference)
    else:
        theta, theta_dot = lean_from_ankle(terms, joints.akx, joints.akx_dot)
    if not abs(theta) <= math.pi / 2:
        raise Rejected(f"lean {theta!r} rad is beyond +-pi/2")
    return acrobot_state(terms, joints.bkx, joints.bkx_dot, theta, theta_dot)


class StampPairer:
    """The latest /joint_states and /imu/data with equal stamps (within ``tolerance`` ns).

    ``add_joints``/``add_imu`` return the pair (joints, imu) when the new message completes one
    newer than the last pair handed out, else None; with ``need_imu`` False (the ankle lean
    source) every new JointState is a pair on its own. ``drift`` is the last stamp difference
    seen between the two latest messages [ns] and ``drifted`` counts the times they were more
    than the tolerance apart with no partner to come (the newer one of a stream overtaken)."""

    def __init__(self, tolerance_ns: int = 0, need_imu: bool = True):
        self.tol = int(tolerance_ns)
        self.need_imu = need_imu
        self.joints: JointSample | None = None
        self.imu: ImuSample | None = None
        self.last_pair = -1
        self.drift = 0
        self.drifted = 0

    def _try(self):
        j, m = self.joints, self.imu
        if j is None:
            return None
        if not self.need_imu:
            if j.stamp > self.last_pair:
                self.last_pair = j.stamp
                return j, m
            return None
        if m is None:
            return None
        self.drift = j.stamp - m.stamp
        if abs(self.drift) <= self.tol:
            stamp = max(j.stamp, m.stamp)
            if stamp > self.last_pair:
                self.last_pair = stamp
                return j, m
        return None

    def add_joints(self, s: JointSample):
        if self.imu is not None and self.need_imu and s.stamp - self.imu.stamp > self.tol and self.joints is not None \
                and self.joints.stamp - self.imu.stamp > self.tol:
            self.drifted += 1  # a second JointState beyond the last Imu: they drift apart
        self.joints = s
        return self._try()

    def add_imu(self, s: ImuSample):
        if self.joints is not None and s.stamp - self.joints.stamp > self.tol and self.imu is not None \
                and self.imu.stamp - self.joints.stamp > self.tol:
            self.drifted += 1
        self.imu = s
        return self._try()


@dataclass
class Watchdog:
    """When no fresh state has arrived within ``timeout`` seconds of the steady clock, the node
    holds. ``fresh(now)`` records a state accepted at steady time ``now``; ``check(now)`` returns
    the reason to hold (or None): 'no state yet', 'no fresh state for X ms'. ``rejected(reason)``
    records the reason a message was refused, which holds until the next fresh state."""

    timeout: float = 0.02
    last_fresh: float = -math.inf
    reason: str | None = None

    def fresh(self, now: float) -> None:
        self.last_fresh = now
        self.reason = None

    def rejected(self, reason: str) -> None:
        self.reason = reason

    def check(self, now: float) -> str | None:
        if self.reason is not None:
            return self.reason
        if self.last_fresh == -math.inf:
            return "no state received yet"
        age = now - self.last_fresh
        if age > self.timeout:
            return f"no fresh state for {age * 1e3:.0f} ms (timeout {self.timeout * 1e3:g} ms)"
        return None


#: at most this many control periods are caught up after unanswered states; more: the controller restarts
MAX_CATCH_UP = 50


def periods_between(last: int, stamp: int, period: float) -> int:
    """Whole control periods from the state answered last (stamp ``last`` [ns]) to ``stamp``
    (at least 1): the controller's calls owed, so a controller that integrates per call (the
    sliding-pd set-points) keeps time when states went unanswered."""
    if last < 0 or period <= 0:
        return 1
    return max(1, int(round((stamp - last) / (period * NS))))


#: stamp_check's answer for a state already answered (a simulator's re-sent state)
REPEAT = "repeat"


def stamp_check(stamp: int, now_ns: int, max_age: float, last_used: int, max_ahead: float | None = None) -> str | None:
    """What to do with a state stamped ``stamp`` [ns] arriving at node time ``now_ns``: None
    (fresh: use it), REPEAT (the stamp of the state answered last: answer it again, without
    calling the controller twice), or why it is refused (hold): older than the last state used
    (out of order), older than ``max_age`` seconds by the node clock, or (``max_ahead`` s, on a
    clock the robot shares: the wall clock) stamped further ahead of it than that. A future
    stamp used would lock every valid state out as "older than the last one used" until the
    clock caught up. On sim time (``max_ahead`` None) a state may run ahead of the last /clock
    heard."""
    if stamp == last_used:
        return REPEAT
    age = (now_ns - stamp) / NS
    if max_ahead is not None and -age > max_ahead:
        return f"state is stamped {-age * 1e3:.1f} ms ahead of the node clock (more than {max_ahead * 1e3:g} ms)"
    if stamp < last_used:
        return f"state stamp {stamp / NS:.6f} s is older than the last one used ({last_used / NS:.6f} s)"
    if age > max_age:
        return f"state is {age * 1e3:.1f} ms old (older than {max_age * 1e3:g} ms)"
    return None


#: ns: a stamp before this (2001-09-09) is not the wall clock: a simulator's time from 0
WALL_CLOCK_EPOCH = 10**18


def clock_hint(stamp: int, use_sim_time: bool) -> str | None:
    """What to set when a refused state's stamp says the clocks differ: stamps near zero on the
    wall clock are a simulator's sim time (--use-sim-time); wall-clock stamps on sim time are a
    robot's (no --use-sim-time)."""
    if not use_sim_time and 0 <= stamp < WALL_CLOCK_EPOCH:
        return (f"states are stamped {stamp / NS:.3f} s from zero while this node runs on the wall clock: a "
                "simulator on sim time? start the controller with --use-sim-time")
    if use_sim_time and stamp >= WALL_CLOCK_EPOCH:
        return ("states are stamped on the wall clock while this node runs on sim time (--use-sim-time): a real "
                "robot or a wall-clock simulator? start the controller without --use-sim-time")
    return None


def reason_kind(reason: str) -> str:
    """A refusal's kind: its text with the numbers taken out, so that the node warns once a second
    per kind, not once per stamp or age."""
    return re.sub(r"[-+]?\d[\d.]*(e[-+]?\d+)?", "#", reason)


@dataclass
class LoopStats:
    """Counts and times of the node's loop since the last report (the 1 Hz log)."""

    commands: int = 0
    holds: int = 0
    states: int = 0
    rejected: int = 0
    latencies: list = field(default_factory=list)  # s: state stamp -> command sent, node clock

    def report(self, elapsed: float) -> dict:
        lat = sorted(self.latencies)
        def pct(p):
            return lat[min(len(lat) - 1, int(p * len(lat)))] if lat else math.nan
        out = {"rate_hz": self.commands / elapsed if elapsed > 0 else math.nan, "holds": self.holds,
               "commands": self.commands, "states": self.states, "rejected": self.rejected,
               "latency_p50_ms": pct(0.5) * 1e3, "latency_p99_ms": pct(0.99) * 1e3,
               "latency_max_ms": (lat[-1] if lat else math.nan) * 1e3}
        self.commands = self.holds = self.states = self.rejected = 0
        self.latencies.clear()
        return out

    def to_json(self) -> dict:
        return asdict(self)


def percentiles(values, ps=(0.5, 0.99)) -> dict:
    """{'p50': .., 'p99': .., 'max': ..} of ``values`` (nearest-rank), NaN when empty."""
    v = sorted(values)
    out = {}
    for p in ps:
        out[f"p{int(round(p * 100))}"] = v[min(len(v) - 1, max(0, math.ceil(p * len(v)) - 1))] if v else math.nan
    out["max"] = v[-1] if v else math.nan
    return out


# ------------------------------------------------------------------ what the node reports

#: the node's /diagnostics levels (diagnostic_msgs/DiagnosticStatus's OK, WARN, ERROR)
OK, WARN, ERROR = 0, 1, 2


@dataclass(frozen=True)
class Diagnosis:
    """One DiagnosticStatus of the node: level (OK, WARN, ERROR), message, and key-value pairs."""

    level: int
    message: str
    values: tuple[tuple[str, str], ...]


def diagnosis(phase: str, report: dict, totals: dict, hold_reason: str | None, extra: dict | None = None) -> Diagnosis:
    """The node's state of the last report interval as diagnostics: OK while it commands every
    state (or is inactive, commanding nothing by design); WARN when it held some of the time or
    refused states; ERROR when it held the whole interval while active (no fresh state: the
    robot is on its own hold). ``phase``: running, holding or inactive; ``report``:
    :meth:`LoopStats.report`; ``totals``: the node's counts since start."""
    commands, holds, rejected = report.get("commands", 0), report.get("holds", 0), report.get("rejected", 0)
    if phase == "inactive":
        level, message = OK, "inactive: commanding nothing"
    elif commands == 0:
        level, message = ERROR, f"holding: {hold_reason or 'no state received yet'}"
    elif holds or rejected:
        level, message = WARN, f"{phase}: {holds} holds, {rejected} states refused" + (
            f" (last: {hold_reason})" if hold_reason else "")
    else:
        level, message = OK, f"{phase}: commanding every state"

    def fmt(v):
        return f"{v:.6g}" if isinstance(v, float) else str(v)

    values = [("phase", phase), ("watchdog", "fresh" if commands and not holds else "holding" if phase != "inactive"
                                  else "inactive"),
              ("last hold reason", hold_reason or "")]
    values += [(k.replace("_", " "), fmt(report[k])) for k in ("rate_hz", "holds", "rejected", "latency_p50_ms",
                                                               "latency_p99_ms", "latency_max_ms") if k in report]
    values += [(f"total {k}", fmt(v)) for k, v in totals.items()]
    values += [(k, fmt(v)) for k, v in (extra or {}).items()]
    return Diagnosis(level, message, tuple(values))


#: the fields of the node's stamped status (a sensor_msgs/JointState on ~/status: ``name`` these,
#: ``position`` their values, ``header.stamp`` the state's, ``header.frame_id`` why: command or
#: "hold: <reason>"); NaN where a field has no value (a hold, a controller without sigma). The five
#: of back_bkx's command are followed by ``sent``: the one value sent with the effort or position
#: interface (NaN with pd, which sends the five)
STATUS_FIELDS = ("q1", "q2", "q1_dot", "q2_dot", "q1_estimate", "q1_dot_estimate", "offset_estimate", "q1_sd",
                 "offset_sd", "sigma", "tau_ff", "q2_ref", "q2d_ref", "kp", "kv",
                 "position", "velocity", "effort", "stiffness", "damping", "sent")


# ------------------------------------------------------------------ command interfaces

#: what the node commands (--command-interface), each a stock ros2_control controller's data:
#: ``pd`` the five interfaces of a MultiInterfaceForwardCommandController (position, velocity,
#: effort, stiffness, damping: the servo in the hardware), ``effort`` one torque for a
#: JointGroupEffortController (the PD servo computed in the node, at its rate, on the measured
#: joint), ``position`` one set-point for a JointGroupPositionController (the hardware's own
#: position servo tracks it; the velocity reference and the effort feed-forward are not sent)
COMMAND_INTERFACES = ("pd", "effort", "position")


def interface_data(interface: str, cmd: WaistCommand, bkx: float = math.nan, bkx_dot: float = math.nan,
                   effort_limit: float = math.inf, position_gains: tuple[float, float] = (math.nan, math.nan),
                   position_range: tuple[float, float] = (-math.inf, math.inf)) -> list[float]:
    """The data of back_bkx's command ``cmd`` in ``interface``, on the measured joint (``bkx``,
    ``bkx_dot``): for ``effort`` the servo's torque ``tau = effort + stiffness (position - bkx) +
    damping (velocity - bkx_dot)``, clipped to +-effort_limit; for ``position`` the set-point at
    which the joint's own servo, of ``position_gains`` (stiffness, damping) and velocity reference
    zero, applies that torque: ``bkx + (tau + damping_hw bkx_dot) / stiffness_hw``, clipped to
    ``position_range``. Where the measured joint is not finite, the hold's value (no torque, the
    command's position): nothing non-finite is sent."""
    if interface == "pd":
        return cmd.to_list()
    if interface not in ("effort", "position"):
        raise ValueError(f"unknown command interface {interface!r} (choose from {', '.join(COMMAND_INTERFACES)})")
    tau = cmd.effort + cmd.stiffness * (cmd.position - bkx) + cmd.damping * (cmd.velocity - bkx_dot)
    if interface == "effort":
        return [min(max(tau, -effort_limit), effort_limit)] if math.isfinite(tau) else [0.0]
    kp_hw, kv_hw = position_gains
    tau = min(max(tau, -effort_limit), effort_limit)
    p = bkx + (tau + kv_hw * bkx_dot) / kp_hw
    if not math.isfinite(p):
        p = cmd.position
    return [min(max(p, position_range[0]), position_range[1])]


def interface_hold(interface: str, hold: WaistCommand) -> list[float]:
    """A hold (``mapping.hold_command``) in ``interface``: ``pd`` the hold itself (the measured
    position, damping only); ``position`` the measured position; ``effort`` zero torque (an effort
    controller keeps its last value: the robot side needs its own command timeout)."""
    if interface == "pd":
        return hold.to_list()
    if interface == "position":
        return [hold.position]
    if interface == "effort":
        return [0.0]
    raise ValueError(f"unknown command interface {interface!r} (choose from {', '.join(COMMAND_INTERFACES)})")


def hardware_command(interface: str, data, position_gains: tuple[float, float] = (0.0, 0.0)) -> WaistCommand:
    """What a robot's hardware applies for the data of ``interface`` (the simulator's side):
    ``pd`` the five as received, ``effort`` the torque alone, ``position`` the hardware's
    position servo with ``position_gains`` (stiffness, damping) towards the set-point at zero
    velocity. ValueError for data of the wrong length."""
    n = {"pd": 5, "effort": 1, "position": 1}.get(interface)
    if n is None:
        raise ValueError(f"unknown command interface {interface!r} (choose from {', '.join(COMMAND_INTERFACES)})")
    if len(data) != n:
        article = "an" if interface[0] in "aeiou" else "a"
        raise ValueError(f"{article} {interface} command has {n} entr{'y' if n == 1 else 'ies'}, got {len(data)}")
    if interface == "pd":
        return WaistCommand.from_list(data)
    if interface == "effort":
        return WaistCommand(0.0, 0.0, float(data[0]), 0.0, 0.0)
    kp, kv = position_gains
    return WaistCommand(float(data[0]), 0.0, 0.0, float(kp), float(kv))
