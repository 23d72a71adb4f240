"""Stand-ins for tests and users: a fake backend with no simulator, and the robot driver stub."""
