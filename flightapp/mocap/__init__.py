"""Motion capture: protocol adapters -> world-frame frames (ENU, z up, m) -> the newest one.

- wire.py: the SITL wire format (MocapFrame, RigidBodyPose, WireConvention, decode_frame).
- receiver.py: MocapReceiver (newest frame wins, allowlist, counters), BodyMap, MocapObservation.
- conventions.py: source axes/units -> the world frame (SourceConvention).
- qualisys.py (QTM RT), natnet.py (OptiTrack NatNet), vicon.py (Vicon Tracker UDP object stream).
- adapters.py: make_mocap_source(mission, clock, ...) picks and configures one from the mission.
- liveview.py: `flightapp mocap MISSION` (run_liveview).
See docs/mocap.md.
"""
