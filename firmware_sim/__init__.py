"""firmware_sim: JSBSim-driven quad-X vehicles (the F450 and a seeded family of others) with their
own flight controller, IMU model, propeller-loss faults and MAVLink 2 output, for training,
testing and demonstrating fdid."""

__version__ = "0.3.1"
