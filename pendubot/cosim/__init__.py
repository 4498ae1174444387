"""Co-simulation of a scenario: the file (toml_file, schema, scenario) and the master that plans and steps the FMUs
(master)."""
