"""Sources of the PendubotPlant FMU: the plain physics module and its thin FMI adapter."""
