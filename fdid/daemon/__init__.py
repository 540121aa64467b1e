"""The ``fdid run`` daemon and ``fdid replay``: MAVLink in, the fault pipeline, alerts out
(STATUSTEXT, FDID_FAULT, the alert log), as a systemd service. It never imports torch."""
