"""Field kit: tools for flying real vehicles (thrust-model calibration from a flight log)."""
