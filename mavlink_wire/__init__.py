"""The MAVLink wire layer the companion and the simulator share: whole MAVLink 2 frames in and
out with precompiled structs (``mavframe``), the message ids and enums both speak
(``mavlink_enums``), MAVLink 2 signing and its key files (``signing``), and what each
autopilot's modes mean (``autopilot_modes``). It imports neither the numeric core
(formation), nor the companion, nor the simulator, nor pymavlink."""
