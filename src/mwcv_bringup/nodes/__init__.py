"""The nodes this package provides: bag player and recorder, the fault relay, the Foxglove
bridge, and the orchestrator's own monitor participant (probe)."""
