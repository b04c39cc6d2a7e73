"""The software-in-the-loop world: physics, mock autopilots, mocap emitter."""
