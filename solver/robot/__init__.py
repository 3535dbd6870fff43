"""Robots: pinocchio models, kinematics, tools, collision distances and IK (thesis 2.5, 3.5.2)."""
