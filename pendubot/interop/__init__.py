"""Other tools: SSP 1.0 export and import (ssp_export, ssp_import, ssp_format), libcosim runs of the exports
(libcosim)."""
