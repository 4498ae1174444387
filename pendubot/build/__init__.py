"""Making the FMUs: the pythonfmu build and model-description completion (fmus), reproducible archives
(archive), the native proxy that guards every call and loads without Python (native_proxy), and the FMI Cross-Check
artifacts (crosscheck)."""
