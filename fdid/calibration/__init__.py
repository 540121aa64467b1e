"""``fdid calibrate``: a base bundle fitted to one vehicle from its own normal flights.

The networks stay as they are; what depends on the vehicle is fitted on its flights only (the
normalisation, the detector's Mahalanobis model, the thresholds, the model gate's scales), and
the false-alarm rate to expect is measured by leaving one flight out at a time. Torch-free: it
runs where the daemon runs.
"""
