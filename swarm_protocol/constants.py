"""Physical constants as the thesis gives them, in one place (law and world both use them)."""

G = 6.673e-11  # [m^3 kg^-1 s^-2], Eq. 6.1
M_EARTH = 5.9742e24  # [kg], Section 6.2
R_EARTH = 6371e3  # [m], Section 6.2
MU_EARTH = G * M_EARTH  # [m^3 s^-2], Eq. 6.4
M_SUN = 1.981e30  # [kg], Section 6.3
D_SUN = 4.54841e5  # [m] the Sun's distance from the Sun-Earth barycentre, Section 6.3
D_EARTH = 1.495891e11  # [m] the Earth's distance from the barycentre, Section 6.3
