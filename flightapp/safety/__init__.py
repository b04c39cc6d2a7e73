"""Safety: preflight checks and the in-flight supervisor (pure: synthetic time in, decisions out)."""
