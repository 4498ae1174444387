"""The Pendubot as host code sees it: the paper's numbers (paper) and its states and operating point (states)."""
