"""The MAVLink dialect the companion decodes and encodes with: pymavlink's ``all``, which
holds ardupilotmega (every ArduPilot message, the same ids and CRCs) and development (what
PX4 v1.17 sends besides: CURRENT_MODE 436, AVAILABLE_MODES 435, GNSS_INTEGRITY 441). PX4's
LINK_NODE_STATUS (8) and TIME_ESTIMATE_TO_TARGET (380) are in no pymavlink dialect: their
frames are counted apart as unknown ids (companion.live.codec)."""

from pymavlink.dialects.v20 import all as mavlink

__all__ = ["mavlink"]
