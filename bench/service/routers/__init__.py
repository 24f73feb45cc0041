"""One router per resource: health, rig, subjects, runs, events, and the control-room page."""
