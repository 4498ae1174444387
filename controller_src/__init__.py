"""Sources of the controller-side FMUs (NoiseSource, KalmanEstimator, LqrGain): plain modules and thin FMI adapters."""
