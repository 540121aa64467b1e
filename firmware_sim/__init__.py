"""firmware_sim: a JSBSim-driven F450 quadcopter with its own flight controller, IMU model,
propeller-loss faults and MAVLink 2 output, for training, testing and demonstrating fdid."""

__version__ = "0.2.0"
