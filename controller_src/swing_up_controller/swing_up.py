"""Swing-up of the Pendubot from hanging down. Standard library only (runs in the SwingUpController FMU).

The law: collocated partial feedback linearization of link 1 (Spong, "The swing up control problem for the
Acrobot", IEEE Control Systems 1995; Spong and Block, "The Pendubot", CDC 1995): the torque that gives link 1 a
commanded acceleration v, for any motion of link 2. The outer loop that commands v comes from an energy Lyapunov
function, in the manner of Fantoni, Lozano and Spong ("Energy based control of the Pendubot", IEEE TAC 2000) and
Astrom and Furuta ("Swinging up a pendulum by energy control", Automatica 2000), written for link 2:

- Link 2's generalized momentum p2 = dL/d(qd2) = m12 qd1 + m22 qd2 does not depend on the torque, and
  E2 = p2^2 / (2 m22) + beta5 g sin(q1 + q2) is the energy link 2 would have if link 1 stopped (zero potential with
  link 2 horizontal; E2 = beta5 g upright at rest). Without friction dE2/dt = qd1 G(q, qd), with
  G = -(beta3 / beta2) (beta5 g cos(q1 + q2) cos q2 + p2 (qd1 + qd2) sin q2): link 1's velocity pumps it.
- V = kpos/2 w^2 + ke/2 (E2_top - E2)^2, w = q1 - pi/2 wrapped into [-pi, pi), has
  dV/dt = qd1 (kpos w - ke (E2_top - E2) G). Link 1 is asked for the velocity
  qd1_ref = -k (kpos w - ke (E2_top - E2) G), which makes dV/dt = -qd1_ref^2 / k <= 0 once qd1 follows it;
  the inner loop asks for v = kv (qd1_ref - qd1), clipped to [-v_max, v_max].
- The torque is then tau = (v - qdd1(tau = 0)) / (dqdd1/dtau), dqdd1/dtau = m22 / det M, clipped to
  [-tau_max, tau_max]. With the torque unclipped link 1 follows v exactly (friction included: the plant's model).

So link 1 settles upright while link 2 gains the energy of its upright rest, and link 2 then approaches upright
along the orbit of that energy; a balancing controller catches it there (pendubot_supervisor).
"""
import math

from ...plant_src import dynamics as dyn
from ..common.lqr import saturate, wrapped

GAIN_NAMES = ("kpos", "ke", "k", "kv", "v_max")
DEFAULT_GAINS = (0.3, 1000.0, 2.0, 20.0, 30.0)   # from a search over 144 gain sets (docs/design.md, "Swing-up")
# 1 N.m: 1.76 times the torque that holds both links horizontal ((beta4 + beta5) g = 0.567 N.m with Table 2), so
# the motor lifts the arm with a margin but cannot throw link 2 up in one stroke
TAU_MAX = 1.0


def link2_energy(p, s, trig=math):
    """(E2, G): link 2's energy if link 1 stopped, and dE2/dt per unit qd1 (see the module docstring).
    s = (q1, q2, qd1, qd2) as the plant orders it."""
    q1, q2, qd1, qd2 = s
    c2 = trig.cos(q2)
    absolute_rate = qd1 + qd2
    p2 = (p.beta2 + p.beta3 * c2) * qd1 + p.beta2 * qd2
    energy = p2 * p2 / (2.0 * p.beta2) + p.beta5 * p.g * trig.sin(q1 + q2)
    rate = -(p.beta3 / p.beta2) * (p.beta5 * p.g * trig.cos(q1 + q2) * c2 + p2 * absolute_rate * trig.sin(q2))
    return energy, rate


def upright_link2_energy(p):
    return p.beta5 * p.g


def linearizing_torque(p, s, v, trig=math):
    """The torque that gives link 1 the acceleration v at state s (collocated partial feedback linearization)."""
    free = dyn.accelerations(p, s, 0.0, trig)[0]            # qdd1 with no torque
    (m11, m12), (_, m22) = dyn.mass_matrix(p, s[1], trig)
    return (v - free) * (m11 * m22 - m12 * m12) / m22           # qdd1 = free + tau m22 / det M


def swing_up_torque(p, s, gains, tau_max, num=None):
    """The law of the module docstring. gains: (kpos, ke, k, kv, v_max); num=numpy for arrays of runs."""
    kpos, ke, k, kv, v_max = gains
    trig = math if num is None else num
    energy, rate = link2_energy(p, s, trig)
    q1, _, qd1, _ = s
    rate_ref = -k * (kpos * wrapped(q1 - math.pi / 2) - ke * (upright_link2_energy(p) - energy) * rate)
    v = saturate(kv * (rate_ref - qd1), v_max, num)
    return saturate(linearizing_torque(p, s, v, trig), tau_max, num)
