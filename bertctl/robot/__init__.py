"""Running the robot: the backend protocol, the PyBullet backend, the backend factory and the episode loop."""
