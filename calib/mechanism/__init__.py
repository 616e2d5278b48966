"""The machine: geometry (Design), inverse and forward kinematics, rotations, frames."""
