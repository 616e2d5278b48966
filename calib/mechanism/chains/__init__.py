"""Kinematic chains of 6-DOF parallel platforms: one interface, one implementation per kind.

UPS (today's legs, calib.mechanism.ik), PUS (carriages on rails, fixed-length rods) and
RSS (rotary cranks, rods); shared/DESIGN.md "Other architectures" gives the models and
the parameter order. Everything above the chain (forward kinematics, later estimation)
sees only `calib.mechanism.chains.interface.ChainSet`.
"""
