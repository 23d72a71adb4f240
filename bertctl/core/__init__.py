"""The pure core: CPG, kinematics, actuator model, rewards, metrics, noise, configuration.

numpy and the standard library only (a test checks it).
"""
