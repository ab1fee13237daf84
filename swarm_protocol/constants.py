"""Physical constants as the thesis gives them, in one place (law and world both use them)."""

G = 6.673e-11  # [m^3 kg^-1 s^-2], Eq. 6.1
M_EARTH = 5.9742e24  # [kg], Section 6.2
R_EARTH = 6371e3  # [m], Section 6.2
MU_EARTH = G * M_EARTH  # [m^3 s^-2], Eq. 6.4
