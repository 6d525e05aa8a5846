"""sim_bridge: a MAVLink point-mass simulator of many vehicles (ArduCopter or PX4 personality).

Run it as ``sim-bridge`` / ``python -m sim_bridge``; see sim_bridge/README.md.
"""
