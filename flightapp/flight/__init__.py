"""Pure flight logic between the core law and the I/O: estimation, references, setpoints, phases.

Like flightapp.core, nothing here does I/O or touches a clock: time is an argument.
"""
