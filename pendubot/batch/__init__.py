"""The batch engine: many runs of one scenario in lockstep on numpy arrays, over the FMUs' own plain modules."""
