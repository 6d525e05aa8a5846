"""The live mode: fly a mission over MAVLink (real autopilots or the bundled simulator).

Module map: ``dialect`` (the only pymavlink import: the dialect), ``codec`` (links, encode/decode, signing, tlog;
whole frames in and out with structs by mavlink_wire.mavframe, from pymavlink's layouts),
``transport`` (the links' own UDP, TCP and serial byte transports),
``messages`` (outgoing messages as plain data; the MAVLink constants are mavlink_wire.mavlink_enums),
``router`` (dispatch by identity, (network, sysid), to the source each vehicle is bound to),
``vehicle_state`` (per-vehicle telemetry),
``clock`` (mission time from the vehicles' own timestamps), ``autopilots`` (ArduPilot /
PX4 strategies), ``commands`` (COMMAND_LONG with ack, time-out and retries), ``runtime``
(the epoll receive/heartbeat/command loop), ``phases`` (connect, streams, arm, take off, land),
``flight`` (the formation control tick), ``timing`` (what the ticks cost: summary.json
``timing``), ``runner`` (one whole run, in order, with its exit code), ``options`` (its
options), ``takeoff`` (a ground start's arming and climb, an airborne start's join),
``report`` (summary.json's content), ``status``
(terminal status), ``events`` (events.log), ``errors`` (the LiveError family),
``signals`` (Ctrl-C/SIGTERM caught as data), ``link_delay`` (TIMESYNC round trips),
``plausibility`` (which positions to believe), ``separation`` (breaches while flying),
``signing_stamp`` (outgoing signing timestamps kept across runs), ``trajectory_stream`` (trajectory.csv
written while flying), ``forward`` (ground stations alongside, --forward), ``bundled`` (the
simulator as child processes, one per network), ``signing_setup`` (SETUP_SIGNING to the vehicles), ``entry``
(CLI glue).
"""
