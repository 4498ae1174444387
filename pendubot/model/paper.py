"""Numbers the paper prints (Table 2, A, B, the LQR weights, K, Qn, Rn, L) and the one setting it leaves out:
its printed L follows from Rn = diag(0.001, 0.01), not from the printed diag(0.001, 0.001).
tests/test_design.py checks what reproduces each of them (pendubot/design/lqg.py)."""
import numpy as np

from pendubot.sources.lqr import PAPER_K               # K = [-59.8531, -38.7811, ...]
from pendubot.sources.dynamics import PAPER_PARAMETERS   # Table 2

__all__ = ["PAPER_K", "PAPER_PARAMETERS", "TS_S", "PAPER_LQR_Q", "PAPER_LQR_R", "PAPER_QN", "PAPER_RN_PRINTED",
           "PAPER_RN_FOR_L", "PAPER_L", "PAPER_A", "PAPER_B", "PAPER_CONTROLLABILITY"]

TS_S = 0.01
PAPER_LQR_Q = np.diag([0.01, 0.1, 0.01, 1.0])
PAPER_LQR_R = np.array([[1.0]])
PAPER_QN = 1e-14 * np.eye(4)
PAPER_RN_PRINTED = np.diag([0.001, 0.001])   # what the paper prints; also the measurement-noise variance we simulate
PAPER_RN_FOR_L = np.diag([0.001, 0.01])      # what its printed L actually follows from
PAPER_L = np.array([[5.5353, -0.2079], [15.536, -0.7785], [-2.0792, 3.3808], [-10.7535, 5.9312]])
PAPER_A = np.array([[0, 1, 0, 0], [7.8312, 0, -0.2631, 0], [0, 0, 0, 1], [-5.8583, 0, 2.8783, 0]])
PAPER_B = np.array([[0], [20.1247], [0], [-21.7213]])
PAPER_CONTROLLABILITY = np.array([[0, 20.1247, 0, 163.3154], [20.1247, 0, 163.3154, 0],
                                  [0, -21.7213, 0, -180.4169], [-21.7213, 0, -180.4169, 0]])
