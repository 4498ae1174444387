"""Other tools: SSP 1.0 export and import (ssp), libcosim runs of the exports (libcosim)."""
