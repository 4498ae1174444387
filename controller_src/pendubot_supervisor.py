"""Supervisor FMU: thin FMI adapter over pendubot_modes. Passes on the swing-up torque or the balancing torque,
switching with hysteresis from the state; the mode, the number of switches and the time of the last switch are
outputs."""
import math

from .runtime import GuardedSlave as Fmi2Slave  # pythonfmu's loader wants the literal "(Fmi2Slave)"
from .runtime import nonfinite_inputs
from . import pendubot_modes as modes
from .pendubot_lqr import STATE_INPUTS

STATE = STATE_INPUTS
TORQUES = (("tau_swing_up", "torque of the swing-up controller"), ("tau_balance", "torque of the balancing controller"))
STATE_NAMES = tuple(n for n, _, _ in STATE)
INPUT_NAMES = STATE_NAMES + tuple(n for n, _ in TORQUES)


class Supervisor(Fmi2Slave):
    description = ("Mode switch for swing-up and balancing: mode 0 passes on tau_swing_up, mode 1 tau_balance. "
                   "Switches to 1 when the balancing LQR's cost-to-go x' P x <= catch_level (x = [q1 - pi/2, qd1, "
                   "q2, qd2], angles wrapped into [-pi, pi); P: the Riccati solution of that LQR's design, the "
                   "paper's by default), back to 0 when |q1 - pi/2| or |q2| > release_angle. The mode at a "
                   "communication point follows from the inputs there and the mode before; switch_time is the "
                   "time of the last switch (-1 before the first).")
    author = "Pendubot LQG component set"
    version = "0.1.0"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        for name, unit, text in STATE:
            self.real(name, -math.pi / 2 if name == "q1" else 0.0, "input", text, unit)
        for name, text in TORQUES:
            self.real(name, 0.0, "input", text, "N.m")
        self.real("tau", 0.0, "output", "the torque of the controller the mode selects", "N.m", getter=self._torque,
                  depends_on=INPUT_NAMES)
        self.integer("mode", modes.SWING_UP, "output", "0: swinging up, 1: balancing", getter=self._mode_now,
                     depends_on=STATE_NAMES)
        self.real("switch_time", -1.0, "output", "time of the last switch between the modes (-1 before the first)",
                  "s", getter=self._switch_time_now, depends_on=STATE_NAMES)
        self.integer("switches", 0, "output", "number of switches so far", getter=self._switches_now,
                     depends_on=STATE_NAMES)
        for i in range(4):
            for j in range(4):
                self.real(f"P_{i + 1}{j + 1}", modes.PAPER_LQR_P[i][j], "parameter", f"P[{i + 1},{j + 1}]: the "
                          f"balancing LQR's Riccati solution (symmetric), for x = [q1 - pi/2, qd1, q2, qd2]")
        self.real("catch_level", modes.CATCH_LEVEL, "parameter", "balancing starts when x' P x <= catch_level",
                  minimum=0.0)
        self.real("release_angle", modes.RELEASE_ANGLE, "parameter", "balancing ends beyond this angle from upright, "
                  "in q1 or in q2", "rad", minimum=0.0)
        self.integer("mode_0", modes.SWING_UP, "parameter", "the mode before the first communication point",
                     variability="fixed", minimum=0, maximum=1)
        self._mode, self._switch_time, self._switches = modes.SWING_UP, -1.0, 0
        self.refresh_outputs()

    def _committed_mode(self):
        return self._mode if self._state_ready else int(self.mode_0)

    def _mode_now(self):
        s = tuple(getattr(self, n) for n in STATE_NAMES)
        return modes.next_mode(self._committed_mode(), s, self._P(), self.catch_level, self.release_angle)

    def _P(self):
        return [[float(getattr(self, f"P_{i + 1}{j + 1}")) for j in range(4)] for i in range(4)]

    def _switches_now(self):
        return self._switches + (self._mode_now() != self._committed_mode())

    def _switch_time_now(self):
        if self._mode_now() != self._committed_mode() and self._next_time is not None:
            return self._next_time
        return self._switch_time

    def _torque(self):
        return self.tau_balance if self._mode_now() == modes.BALANCE else self.tau_swing_up

    def parameter_problems(self):
        problems = modes.region_problems(self._P(), float(self.catch_level), float(self.release_angle))
        if int(self.mode_0) not in modes.MODES:
            problems.append(f"parameter mode_0 = {self.mode_0}; use 0 (swinging up) or 1 (balancing)")
        return problems

    def initialize_state(self):
        self._mode, self._switch_time, self._switches = int(self.mode_0), -1.0, 0

    def input_problems(self):
        return nonfinite_inputs(self, INPUT_NAMES)

    def advance(self, t, h):
        mode = self._mode_now()
        if mode != self._mode:   # the time _switch_time_now reported (t within the guard's tolerance of it)
            self._mode, self._switch_time, self._switches = mode, self._next_time, self._switches + 1

    def internal_state(self):
        return {"mode": self._mode, "switch_time": self._switch_time, "switches": self._switches}

    def restore_internal_state(self, state):
        if state is None:
            self.initialize_state()
            return
        if not (isinstance(state, dict) and sorted(state) == ["mode", "switch_time", "switches"]
                and state["mode"] in modes.MODES and isinstance(state["switches"], int)
                and isinstance(state["switch_time"], (int, float)) and math.isfinite(state["switch_time"])):
            raise ValueError(f"the supervisor state {state!r:.60} is malformed")
        self._mode, self._switch_time, self._switches = state["mode"], float(state["switch_time"]), state["switches"]
