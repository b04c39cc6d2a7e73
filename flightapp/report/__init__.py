"""Rendering of analysis results: rich text for people, stable JSON for scripts (docs/check-json.md)."""
