"""Campaigns of SITL flights: many lockstep flights with varied parameters and faults, their
results in columns, and the report (docs/campaigns.md). `flightapp campaign` is the command."""
