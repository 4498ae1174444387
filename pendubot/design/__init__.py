"""Controller and filter design (python-control, offline): LQR and Kalman gains for the linearized Pendubot (lqg),
and the scenario [design] block turned into parameter values (block)."""
