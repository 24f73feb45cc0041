"""Host side of the rig interface control document.

CAN frame codecs and node supervision, the calibrated sensor streams aligned on the sample
index, the shaker output module, the MAVLink motion platform and the safety inputs. Drivers
never know whether the rig is real or simulated; only the clock does.
"""
