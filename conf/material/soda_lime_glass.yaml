# Soda-lime glass (DESIGN §6: rho ~2500, E 70 GPa, design bending strength 45 MPa, brittle).
name: soda_lime_glass
density_kg_m3: 2500.0
strength_pa: 45.0e6
youngs_modulus_pa: 70.0e9
poisson_ratio: 0.22
brittle: true
safety_factor: 1.5         # brittle: no yield before fracture
k_m: 1.0
friction_static: 0.6       # glass on metal 0.5-0.7
friction_dynamic: 0.5
restitution: 0.05
