"""Physical constants: one definition of each, imported by every package (kinematics is the lowest layer)."""

#: standard gravity (m/s^2)
G_MPS2 = 9.80665
