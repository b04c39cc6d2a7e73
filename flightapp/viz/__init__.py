"""Views of a flight for other tools: Foxglove scenes in the flight log and live (docs/foxglove.md)."""
