"""The ExtendedKalmanEstimator component: the extended Kalman filter on the nonlinear Pendubot model (ekf).
A drop-in for KalmanEstimator: the same inputs and outputs, Qn, Rn, P0, initial estimate, form and sensors
(estimator); in place of Ad, Bd, M and the operating point it has the model's physical parameters."""
from ...fmu_runtime.component import integer, real
from ..common.estimator import Estimator, estimator_variables, noise_matrices
from ...plant_src import dynamics as dyn
from . import ekf
from ..common import kalman_defaults as defaults

MAX_SUBSTEPS = 1000  # a bound, so that a huge value cannot make one doStep run for hours


class ExtendedKalmanEstimator(Estimator):
    description = ("Extended Kalman filter for the Pendubot: predicts with the nonlinear model (paper Table 2 "
                   "parameters by default, RK4 substeps) and linearizes it at every estimate (analytic Jacobian); "
                   "measures q1, q2 (y1, y2), with sensors 4 also qd1, qd2 (y3, y4). Absolute angles throughout. "
                   "form 0: filter, outputs x(k|k) after using y_k; form 1: predictor, outputs x(k|k-1). u is the "
                   "torque applied over the coming step (used in doStep only). var_q1, var_qd1, var_q2, var_qd2: "
                   "diagonal of the filter's error covariance of the reported estimate (P(0|-1) = P0); they "
                   "depend on no input. Same inputs and outputs as KalmanEstimator.")
    MATRICES = noise_matrices(defaults)
    CHECK = "Qn, the model's parameters and u"
    VARIABLES = estimator_variables(MATRICES, model=(
        *dyn.model_variables(real, prefix="model: "),
        integer("substeps", 2, "parameter", f"RK4 substeps of the prediction per communication step (1 to "
                f"{MAX_SUBSTEPS})", variability="fixed", minimum=1, maximum=MAX_SUBSTEPS),
    ))

    def model_problems(self):
        problems = dyn.parameter_problems({n: float(getattr(self.v, n)) for n in dyn.MODEL_PARAMETERS})
        if not 1 <= int(self.v.substeps) <= MAX_SUBSTEPS:
            problems.append(f"parameter substeps = {self.v.substeps}; use 1 to {MAX_SUBSTEPS}")
        return problems

    def new_filter(self):
        return ekf.ExtendedKalmanFilter(dyn.parameters_of(self.v, self.num), self.matrix("Qn"), self.measured_rn(),
                                        self.x0(), self.matrix("P0"), self.integer("substeps"), self.trig)

    def retune(self):
        self.filter.set_model(dyn.parameters_of(self.v, self.num), self.matrix("Qn"), self.measured_rn())
        self.changed()
