"""The live mode: fly a mission over MAVLink (real autopilots or the bundled simulator).

Module map: ``codec`` (the only pymavlink importer: links, encode/decode, tlog),
``messages`` (outgoing messages as plain data), ``enums`` (MAVLink constants),
``router`` (dispatch by source system id), ``vehicle_state`` (per-vehicle telemetry),
``clock`` (mission time from the vehicles' own timestamps), ``autopilots`` (ArduPilot /
PX4 strategies), ``commands`` (COMMAND_LONG with ack, time-out and retries), ``runtime``
(the receive/heartbeat/command loop), ``phases`` (connect, streams, arm, take off, land),
``flight`` (the formation control tick), ``runner`` (one whole run), ``status``
(terminal status), ``events`` (events.log), ``errors`` (the LiveError family),
``signals`` (Ctrl-C/SIGTERM caught as data), ``trajectory_stream`` (trajectory.csv
written while flying), ``bundled`` (the simulator as a child process), ``entry`` (CLI glue).
"""
