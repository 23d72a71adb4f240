"""The real robot: a versioned wire protocol to its driver, two-layer safety, and a driver stub.

See docs/hardware.md. Nothing here imports PyBullet except the stub, which simulates the robot.
"""
