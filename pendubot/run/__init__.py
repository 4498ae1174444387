"""Running one scenario: design, master, recording, metrics, result files (runner) and figures (plots)."""
