"""Pure math of the paper: model, control law, gain design, stability analysis.

Nothing in this package does I/O, touches a clock or imports asyncio.
"""
